//! `sarex-fake-stage`: a stand-in for a stage process, for testing the supervisor without real
//! stages. Not part of a pipeline a user runs.
//!
//! It takes the configuration file the launcher hands a stage (`--config FILE`) and does what
//! `<directory of the pipeline file>/<S>.fake.toml` says (every key optional):
//!
//! ```toml
//! crash_runs = 1         # the first N starts (counted in the run dir) exit early with crash_code
//! crash_code = 3         # exit status of such a start (0: a clean early exit)
//! crash_after_ms = 20    # how long such a start runs
//! exit_after_ms = 500    # otherwise exit after this long with exit_code (absent: keep running)
//! exit_when = "done"     # ... or as soon as <run-dir>/done exists
//! exit_code = 0
//! ignore_sigterm = false # true: SIGTERM is caught and ignored (only SIGKILL stops it)
//! publish_stats = false  # true: publish StageStats on "<S>.stats" every 100 ms (rate_hz = 10,
//!                        # latency p50 = 1 ms, p99 = 2 ms, dropped = the sample count);
//!                        # after the third, <run-dir>/<S>.stats-sent appears
//! stats_after_ms = 0     # the first stats only this long after the start
//! stall_after_stats = 3  # its stats' `published` stops growing after 3 (`received` goes on)
//! summary = { steps = 12, detected = ["cup"] }   # written to <run-dir>/<S>.summary.json on exit
//! ```
//!
//! Each start appends `"<pid> <unix ns>"` to `<run-dir>/<S>.starts`, writes its pid to
//! `<run-dir>/<S>.pid`, and prints one line to stdout and one to stderr. On SIGTERM (unless
//! ignored) it writes its summary and exits with status 0.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::{Node, NodeBuilder, ServiceName, SignalHandlingMode, ipc};
use iceoryx2_bb_posix::signal::SignalHandler;
use sarex_ipc_types::{SampleHeader, StageStats};
use sarex_stage_runtime::process::StageLaunch;

struct Args {
    /// The directory of the pipeline file.
    dir: PathBuf,
    stage: String,
    run_dir: PathBuf,
    index: u32,
    prefix: String,
}

/// `--config FILE`, as a real stage: the fake reads the same file.
fn parse_args() -> Result<Args, String> {
    let mut args = std::env::args_os().skip(1);
    let path = match (args.next(), args.next()) {
        (Some(flag), Some(path)) if flag == "--config" => PathBuf::from(path),
        _ => return Err("usage: --config FILE".into()),
    };
    let config = StageLaunch::read(&path)?.config;
    Ok(Args {
        dir: config.base_dir,
        stage: config.name,
        run_dir: config.run_dir,
        index: config.index,
        prefix: config.prefix,
    })
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => ExitCode::from(code),
        Err(error) => {
            eprintln!("fake stage: {error}");
            ExitCode::from(101)
        }
    }
}

fn int(behaviour: &toml::Table, key: &str) -> Option<i64> {
    behaviour.get(key).and_then(toml::Value::as_integer)
}

fn run() -> Result<u8, String> {
    let args = parse_args()?;
    let behaviour_path = args.dir.join(format!("{}.fake.toml", args.stage));
    let behaviour: toml::Table = match std::fs::read_to_string(&behaviour_path) {
        Ok(text) => text
            .parse()
            .map_err(|e| format!("{}: {e}", behaviour_path.display()))?,
        Err(_) => toml::Table::new(),
    };
    // Catch SIGTERM and SIGINT (iceoryx2's handler records them) before the start is visible.
    let _ = SignalHandler::termination_requested();
    let pid = std::process::id();
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let starts_path = args.run_dir.join(format!("{}.starts", args.stage));
    let mut starts = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&starts_path)
        .map_err(|e| format!("{}: {e}", starts_path.display()))?;
    starts
        .write_all(format!("{pid} {nanos}\n").as_bytes())
        .map_err(|e| e.to_string())?;
    drop(starts);
    let start_number = std::fs::read_to_string(&starts_path).map_or(1, |t| t.lines().count()) as i64;
    let pid_path = args.run_dir.join(format!("{}.pid", args.stage));
    let tmp = pid_path.with_extension("pid.tmp");
    std::fs::write(&tmp, pid.to_string()).map_err(|e| e.to_string())?;
    std::fs::rename(&tmp, &pid_path).map_err(|e| e.to_string())?;

    println!("start {start_number} pid {pid}");
    eprintln!("stderr of start {start_number}");

    let summary = || -> Result<(), String> {
        if let Some(summary) = behaviour.get("summary") {
            let json = serde_json::to_string(summary).map_err(|e| e.to_string())?;
            let path = args.run_dir.join(format!("{}.summary.json", args.stage));
            std::fs::write(&path, json).map_err(|e| format!("{}: {e}", path.display()))?;
        }
        Ok(())
    };

    let code = |key: &str, default: i64| int(&behaviour, key).unwrap_or(default).clamp(0, 255) as u8;
    if start_number <= int(&behaviour, "crash_runs").unwrap_or(0) {
        std::thread::sleep(Duration::from_millis(
            int(&behaviour, "crash_after_ms").unwrap_or(20).max(0) as u64,
        ));
        println!("crashing");
        return Ok(code("crash_code", 3));
    }
    let exit_after = int(&behaviour, "exit_after_ms").map(|ms| Duration::from_millis(ms.max(0) as u64));
    let exit_when = behaviour
        .get("exit_when")
        .and_then(toml::Value::as_str)
        .map(|name| args.run_dir.join(name));
    let ignore_sigterm = behaviour
        .get("ignore_sigterm")
        .and_then(toml::Value::as_bool)
        .unwrap_or(false);
    let stats = match behaviour.get("publish_stats").and_then(toml::Value::as_bool) {
        Some(true) => Some(StatsPublisher::new(&args)?),
        _ => None,
    };
    let started = Instant::now();
    let mut next_stats =
        started + Duration::from_millis(int(&behaviour, "stats_after_ms").unwrap_or(0).max(0) as u64);
    let mut sent = 0;
    loop {
        if let Some(stats) = &stats
            && Instant::now() >= next_stats
        {
            sent += 1;
            let published = int(&behaviour, "stall_after_stats").map_or(sent, |n| sent.min(n.max(0) as u64));
            stats.publish(args.index, published, sent)?;
            if sent == 3 {
                let marker = args.run_dir.join(format!("{}.stats-sent", args.stage));
                std::fs::write(marker, "3").map_err(|e| e.to_string())?;
            }
            next_stats += Duration::from_millis(100);
        }
        if SignalHandler::termination_requested() {
            if ignore_sigterm {
                println!("ignoring SIGTERM");
            } else {
                println!("terminated");
                summary()?;
                return Ok(0);
            }
        }
        if exit_after.is_some_and(|d| started.elapsed() >= d)
            || exit_when.as_ref().is_some_and(|p| p.exists())
        {
            println!("exiting");
            summary()?;
            return Ok(code("exit_code", 0));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Publishes `StageStats` the way a real stage does: on `"{stage}.stats"` under the run prefix.
struct StatsPublisher {
    publisher: Publisher<ipc::Service, StageStats, SampleHeader>,
    _node: Node<ipc::Service>,
}

impl StatsPublisher {
    fn new(args: &Args) -> Result<Self, String> {
        let config = sarex_pipeline::launch::iceoryx_config(&args.prefix).map_err(|e| e.to_string())?;
        let node = NodeBuilder::new()
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| format!("node: {e:?}"))?;
        let name = ServiceName::new(&format!("{}.stats", args.stage)).map_err(|e| format!("{e:?}"))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<StageStats>()
            .user_header::<SampleHeader>()
            .open_or_create()
            .map_err(|e| format!("service: {e:?}"))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| format!("publisher: {e:?}"))?;
        Ok(StatsPublisher {
            publisher,
            _node: node,
        })
    }

    fn publish(&self, stage: u32, published: u64, sent: u64) -> Result<(), String> {
        let stats = StageStats {
            stage,
            state: 1,
            received: sent,
            published,
            dropped: sent,
            latency_p50_ns: 1_000_000,
            latency_p99_ns: 2_000_000,
            rate_hz: 10.0,
            ..StageStats::default()
        };
        let mut sample = self.publisher.loan_uninit().map_err(|e| format!("loan: {e:?}"))?;
        sample.user_header_mut().sequence = sent;
        sample
            .write_payload(stats)
            .send()
            .map_err(|e| format!("send: {e:?}"))?;
        Ok(())
    }
}
