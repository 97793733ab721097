//! The children of a run: one process per stage in its own process group, its output read
//! line by line on threads of its own, its restarts counted; dropping them kills and reaps
//! every child still running.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

use rustix::process::{Pid, Signal, kill_process_group};

use super::options::LaunchOptions;
use super::report::{StageReport, StageState};
use super::status::StatusView;
use crate::model::{Pipeline, RestartPolicy};

/// One stage's process and bookkeeping.
pub(super) struct Slot {
    pub(super) index: usize,
    pub(super) name: String,
    pub(super) program: PathBuf,
    pub(super) args: Vec<OsString>,
    pub(super) policy: RestartPolicy,
    pub(super) child: Option<Child>,
    pub(super) state: StageState,
    pub(super) restarts: u32,
    pub(super) consecutive: u32,
    pub(super) started_at: Option<Instant>,
    /// Its current process has published stats (so its ports exist).
    pub(super) reported: bool,
    pub(super) restart_at: Option<Instant>,
    /// When its last process exited, until a restarted one reports running.
    pub(super) exited_at: Option<Instant>,
    /// Per restart, the time from the exit to the new process reporting running.
    pub(super) recoveries: Vec<Duration>,
    pub(super) last_exit: Option<ExitStatus>,
    pub(super) error: Option<String>,
    pub(super) pids: Vec<u32>,
}

impl Slot {
    /// Slot `index` called `s<index>`, running `program args`, with the default policy.
    #[cfg(test)]
    pub(super) fn for_test(index: usize, program: &str, args: &[&str]) -> Slot {
        Slot::new(
            index,
            format!("s{index}"),
            program.into(),
            args.iter().map(OsString::from).collect(),
            RestartPolicy::default(),
        )
    }

    /// A slot not yet started: stage `index` called `name`, run as `program args`.
    pub(super) fn new(
        index: usize,
        name: String,
        program: PathBuf,
        args: Vec<OsString>,
        policy: RestartPolicy,
    ) -> Slot {
        Slot {
            index,
            name,
            program,
            args,
            policy,
            child: None,
            state: StageState::NotStarted,
            restarts: 0,
            consecutive: 0,
            started_at: None,
            reported: false,
            restart_at: None,
            exited_at: None,
            recoveries: Vec::new(),
            last_exit: None,
            error: None,
            pids: Vec::new(),
        }
    }

    pub(super) fn report(&self) -> StageReport {
        StageReport {
            name: self.name.clone(),
            state: self.state,
            restarts: self.restarts,
            recoveries: self.recoveries.clone(),
            last_exit: self.last_exit,
            pids: self.pids.clone(),
            error: self.error.clone(),
            summary: None,
            summary_error: None,
            last_stats: None,
        }
    }
}

/// A line of output from a child, or the end of one of its streams.
pub(super) enum Event {
    Line { slot: usize, stderr: bool, text: String },
    Closed,
}

/// Every child of the run. Dropping it kills (SIGKILL) and reaps every child still running:
/// the guard that keeps a launcher error or panic from leaving children behind.
pub(super) struct Children {
    pub(super) slots: Vec<Slot>,
    pub(super) tx: Sender<Event>,
    pub(super) rx: Receiver<Event>,
    pub(super) open_streams: usize,
    pub(super) pending: VecDeque<Event>,
}

impl Children {
    /// The slots of `pipeline`'s stages, not yet started: each runs as
    /// `PROGRAM --config FILE` with its file of `configs` (in stage order).
    pub(super) fn new(pipeline: &Pipeline, options: &LaunchOptions, configs: &[PathBuf]) -> Self {
        let slots = pipeline
            .stages
            .iter()
            .zip(configs)
            .map(|(stage, config)| {
                let mut argv: Vec<OsString> = Vec::new();
                let program = match &stage.binary {
                    Some(binary) => binary.clone(),
                    None => {
                        argv.push("stage".into());
                        argv.push(stage.kind.clone().into());
                        options.stage_exe.clone()
                    }
                };
                argv.extend(["--config".into(), config.clone().into()]);
                Slot::new(stage.index, stage.name.clone(), program, argv, stage.restart)
            })
            .collect();
        Children::with_slots(slots)
    }

    /// Children for `slots`, none started.
    pub(super) fn with_slots(slots: Vec<Slot>) -> Self {
        let (tx, rx) = mpsc::channel();
        Children {
            slots,
            tx,
            rx,
            open_streams: 0,
            pending: VecDeque::new(),
        }
    }

    /// Starts stage `index`'s process, in its own process group, with reader threads on its
    /// stdout and stderr.
    pub(super) fn start(&mut self, index: usize) -> std::io::Result<()> {
        let slot = &mut self.slots[index];
        let result = Command::new(&slot.program)
            .args(&slot.args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn();
        let mut child = match result {
            Ok(child) => child,
            Err(e) => {
                slot.error = Some(format!("{}: {e}", slot.program.display()));
                slot.state = StageState::Failed;
                return Err(e);
            }
        };
        slot.pids.push(child.id());
        slot.started_at = Some(Instant::now());
        slot.reported = false;
        slot.restart_at = None;
        slot.state = StageState::Starting;
        if let Some(stdout) = child.stdout.take()
            && spawn_reader(stdout, slot.index, false, self.tx.clone())
        {
            self.open_streams += 1;
        }
        if let Some(stderr) = child.stderr.take()
            && spawn_reader(stderr, slot.index, true, self.tx.clone())
        {
            self.open_streams += 1;
        }
        slot.child = Some(child);
        Ok(())
    }

    /// If stage `index`'s process has exited: reaps it, kills what it left in its process
    /// group, and returns its status.
    pub(super) fn try_reap(&mut self, index: usize) -> Option<ExitStatus> {
        let slot = &mut self.slots[index];
        let child = slot.child.as_mut()?;
        let status = match child.try_wait() {
            Ok(Some(status)) => status,
            Ok(None) => return None,
            // Cannot happen for our own unreaped child; treat as gone.
            Err(_) => ExitStatus::from_raw(1 << 8),
        };
        let pid = child.id();
        slot.child = None;
        slot.last_exit = Some(status);
        signal_group(pid, Signal::KILL);
        Some(status)
    }

    /// SIGTERM to every running child's group, `grace` to exit, then SIGKILL; reaps all.
    pub(super) fn stop(&mut self, grace: Duration, out: &StatusView) {
        // Those that exited on their own since the last look were not stopped.
        for index in 0..self.slots.len() {
            if self.try_reap(index).is_some() {
                self.slots[index].state = StageState::Exited;
            }
        }
        for slot in &mut self.slots {
            if slot.state == StageState::Restarting {
                slot.state = StageState::Stopped;
            }
            if let Some(child) = &slot.child {
                signal_group(child.id(), Signal::TERM);
            }
        }
        let deadline = Instant::now() + grace;
        loop {
            for index in 0..self.slots.len() {
                if self.try_reap(index).is_some() {
                    let slot = &mut self.slots[index];
                    if matches!(slot.state, StageState::Starting | StageState::Running) {
                        slot.state = StageState::Stopped;
                    }
                }
            }
            if self.slots.iter().all(|s| s.child.is_none()) {
                return;
            }
            if Instant::now() >= deadline {
                break;
            }
            self.print_output(out, Duration::from_millis(10));
        }
        for slot in &mut self.slots {
            if let Some(mut child) = slot.child.take() {
                out.note(&format!(
                    "`{}` did not stop within {:.1} s of SIGTERM: SIGKILL",
                    slot.name,
                    grace.as_secs_f64()
                ));
                signal_group(child.id(), Signal::KILL);
                slot.last_exit = child.wait().ok();
                slot.state = StageState::Stopped;
            }
        }
    }

    /// Prints the children's output lines that arrive within `wait` (at least the ones
    /// already there).
    pub(super) fn print_output(&mut self, out: &StatusView, wait: Duration) {
        let mut batch = Vec::new();
        match self.rx.recv_timeout(wait) {
            Ok(event) => self.pending.push_back(event),
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {}
        }
        while let Ok(event) = self.rx.try_recv() {
            self.pending.push_back(event);
        }
        while let Some(event) = self.pending.pop_front() {
            match event {
                Event::Line { slot, stderr, text } => {
                    batch.push((stderr, format!("[{}] {text}", self.slots[slot].name)));
                }
                Event::Closed => self.open_streams = self.open_streams.saturating_sub(1),
            }
        }
        out.lines(&batch);
    }

    /// Prints the remaining output, until every stream is closed or `limit` has passed (a
    /// stream stays open while something the child started still holds it).
    pub(super) fn drain_output(&mut self, out: &StatusView, limit: Duration) {
        let deadline = Instant::now() + limit;
        while self.open_streams > 0 && Instant::now() < deadline {
            self.print_output(out, Duration::from_millis(20));
        }
        self.print_output(out, Duration::ZERO);
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for slot in &mut self.slots {
            if let Some(mut child) = slot.child.take() {
                signal_group(child.id(), Signal::KILL);
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

/// Sends `signal` to the process group led by `pid` (a child started with its own group);
/// a group that no longer exists is fine.
pub(super) fn signal_group(pid: u32, signal: Signal) {
    if let Some(pid) = i32::try_from(pid).ok().and_then(Pid::from_raw) {
        let _ = kill_process_group(pid, signal);
    }
}

/// Starts a thread sending `stream`'s lines; returns whether it started.
pub(super) fn spawn_reader<R: Read + Send + 'static>(
    stream: R,
    slot: usize,
    stderr: bool,
    tx: Sender<Event>,
) -> bool {
    std::thread::Builder::new()
        .name(format!("sarex-output-{slot}"))
        .spawn(move || {
            let mut reader = BufReader::new(stream);
            let mut buffer = Vec::new();
            loop {
                buffer.clear();
                match reader.read_until(b'\n', &mut buffer) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {
                        while buffer.last().is_some_and(|&b| b == b'\n' || b == b'\r') {
                            buffer.pop();
                        }
                        let text = String::from_utf8_lossy(&buffer).into_owned();
                        if tx.send(Event::Line { slot, stderr, text }).is_err() {
                            break;
                        }
                    }
                }
            }
            let _ = tx.send(Event::Closed);
        })
        .is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launch::ipc;

    fn slot(index: usize, program: &str, args: &[&str]) -> Slot {
        Slot::for_test(index, program, args)
    }

    fn children(slots: Vec<Slot>) -> Children {
        Children::with_slots(slots)
    }

    #[test]
    fn dropping_the_children_kills_and_reaps_them() {
        let mut children = children(vec![slot(0, "sleep", &["30"]), slot(1, "sleep", &["30"])]);
        children.start(0).unwrap();
        children.start(1).unwrap();
        let pids: Vec<u32> = children.slots.iter().flat_map(|s| s.pids.clone()).collect();
        assert_eq!(pids.len(), 2);
        assert!(pids.iter().all(|&pid| ipc::process_exists(pid)));
        drop(children); // what happens when the launcher errors or panics
        for pid in pids {
            assert!(!ipc::process_exists(pid), "{pid} is still there");
        }
    }

    #[test]
    fn a_program_that_does_not_exist_is_a_start_error() {
        let mut children = children(vec![slot(0, "/nonexistent/stage", &[])]);
        assert!(children.start(0).is_err());
        assert_eq!(children.slots[0].state, StageState::Failed);
        assert!(
            children.slots[0]
                .error
                .as_deref()
                .unwrap()
                .starts_with("/nonexistent/stage: ")
        );
    }
}
