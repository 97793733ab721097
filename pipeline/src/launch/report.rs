//! What a run reports when it is over: how it ended ([`Outcome`]), each stage's state, exits,
//! restarts and summary ([`StageReport`]), and the whole ([`RunReport`], shown as the summary
//! `sarex run` prints, or as JSON).

use std::fmt;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::Duration;

use sarex_ipc_types::StageStats;

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The source stage exited with status 0 (or, without a source, every stage exited
    /// cleanly).
    EpisodeEnd,
    /// The source exited with status 0 after using the whole step budget (its summary's
    /// `steps` reached `max_steps`).
    StepBudget,
    /// The wall-time limit was reached.
    WallTime,
    /// Stopped by SIGINT/SIGTERM or [`LaunchOptions::interrupt`](super::LaunchOptions::interrupt).
    Interrupted,
    /// A stage failed with no restart left.
    StageFailed {
        /// The stage.
        stage: String,
    },
    /// Another host of the pipeline ended its run, which ends this host's: the one with the
    /// source, or one whose stage failed.
    HostEnded {
        /// The host.
        host: String,
        /// How its run ended.
        outcome: String,
        /// Whether that was a normal end.
        success: bool,
    },
}

impl Outcome {
    /// Whether the episode ended normally (episode end or step budget): exit code 0.
    pub fn is_success(&self) -> bool {
        match self {
            Outcome::HostEnded { success, .. } => *success,
            other => matches!(other, Outcome::EpisodeEnd | Outcome::StepBudget),
        }
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::EpisodeEnd => f.write_str("episode end"),
            Outcome::StepBudget => f.write_str("step budget"),
            Outcome::WallTime => f.write_str("wall time"),
            Outcome::Interrupted => f.write_str("interrupted"),
            Outcome::StageFailed { stage } => write!(f, "stage `{stage}` failed"),
            Outcome::HostEnded { host, outcome, .. } => write!(f, "host `{host}` ended: {outcome}"),
        }
    }
}

/// What a stage is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageState {
    /// Not started yet: the source waits for the other stages (or the run ended first).
    NotStarted,
    /// Started; no stats yet and alive for less than a second.
    Starting,
    /// Running (publishing stats, or alive for a second).
    Running,
    /// Exited; waiting out the backoff before it is started again.
    Restarting,
    /// Exited and not restarted (a clean exit, or its policy says so).
    Exited,
    /// Failed with no restart left (or could not be started).
    Failed,
    /// Stopped by the launcher at the end of the run.
    Stopped,
    /// Placed on another host: run and supervised there (its status comes over the link).
    Remote,
}

impl fmt::Display for StageState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            StageState::NotStarted => "not started",
            StageState::Starting => "starting",
            StageState::Running => "running",
            StageState::Restarting => "restarting",
            StageState::Exited => "exited",
            StageState::Failed => "failed",
            StageState::Stopped => "stopped",
            StageState::Remote => "remote",
        })
    }
}

/// One stage's part of a [`RunReport`].
#[derive(Debug, Clone)]
pub struct StageReport {
    /// Stage name.
    pub name: String,
    /// State at the end.
    pub state: StageState,
    /// Restarts over the run.
    pub restarts: u32,
    /// Per restart whose process came up, the time from the exit to the new process
    /// reporting running (its backoff included).
    pub recoveries: Vec<Duration>,
    /// How its last process ended.
    pub last_exit: Option<ExitStatus>,
    /// The pid of every process started for it, in order.
    pub pids: Vec<u32>,
    /// Why it could not be started, if so.
    pub error: Option<String>,
    /// `<run-dir>/<stage>.summary.json`, if the stage wrote one (a JSON object).
    pub summary: Option<serde_json::Map<String, serde_json::Value>>,
    /// Why the summary could not be read, if it exists but is not a JSON object.
    pub summary_error: Option<String>,
    /// The last `StageStats` the stage published, if any arrived.
    pub last_stats: Option<StageStats>,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The pipeline's name.
    pub pipeline: String,
    /// How the run ended.
    pub outcome: Outcome,
    /// Launch to the end of cleanup.
    pub wall_time: Duration,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Whether the run directory was kept (given by the caller).
    pub run_dir_kept: bool,
    /// The stages, in file order.
    pub stages: Vec<StageReport>,
    /// iceoryx2 and shared-memory entries with the prefix that could not be removed (empty
    /// after a clean run).
    pub leftovers: Vec<PathBuf>,
    /// What the stall watchdog said during the run (empty: no stall).
    pub stalls: Vec<String>,
    /// The host this run was, on a pipeline placed on several.
    pub host: Option<String>,
    /// What the link to the other hosts carried (a run with `--host` only).
    pub link: Option<super::LinkReport>,
}

/// One search target's outcome in a run: found or declared absent at a frame, or missed.
struct TargetOutcome<'a> {
    class: &'a str,
    outcome: &'static str,
    /// The frame it was found or declared absent at, `-` when missed.
    frame: String,
}

impl RunReport {
    /// The first stage summary's value under `key`, in file order.
    fn summary_value(&self, key: &str) -> Option<&serde_json::Value> {
        self.stages.iter().find_map(|s| s.summary.as_ref()?.get(key))
    }

    /// Each search target's outcome, from the stages' summaries (none if no stage reported
    /// targets).
    fn target_outcomes(&self) -> Option<Vec<TargetOutcome<'_>>> {
        let targets = self.summary_value("targets_found")?.as_array()?;
        let absent = self.summary_value("absent").and_then(|a| a.as_array());
        Some(
            targets
                .iter()
                .map(|t| {
                    let class = t["class"].as_str().unwrap_or("?");
                    let declared = absent.and_then(|a| a.iter().find(|d| d["class"].as_str() == Some(class)));
                    let (outcome, frame) = match (t["frame"].as_u64(), declared) {
                        (Some(f), _) => ("found", f.to_string()),
                        (None, Some(d)) => (
                            "absent",
                            d["frame"].as_u64().map_or("?".into(), |f| f.to_string()),
                        ),
                        (None, None) => ("missed", "-".into()),
                    };
                    TargetOutcome {
                        class,
                        outcome,
                        frame,
                    }
                })
                .collect(),
        )
    }

    /// The episode in one line, for a table: how it ended, its steps and each target's
    /// outcome ("step budget, 900 steps: desk found 651, fork missed"); none if no stage
    /// reported targets.
    pub fn episode_brief(&self) -> Option<String> {
        let targets = self.target_outcomes()?;
        let ended = self.summary_value("outcome").and_then(|o| o.as_str());
        let steps = self.summary_value("steps").map(|s| s.to_string());
        let mut out = format!(
            "{}, {} steps: ",
            ended.unwrap_or("?"),
            steps.as_deref().unwrap_or("?")
        );
        if targets.is_empty() {
            out.push_str("no search target chosen");
        }
        let each: Vec<String> = (targets.iter())
            .map(|t| match t.outcome {
                "missed" => format!("{} missed", t.class),
                outcome => format!("{} {outcome} {}", t.class, t.frame),
            })
            .collect();
        out.push_str(&each.join(", "));
        Some(out)
    }

    /// The episode as a person reads it, from the stages' summaries (none if no stage
    /// reported targets): how it ended, each target's outcome with its frame, the inferred
    /// activities.
    pub fn episode_lines(&self) -> Option<String> {
        use std::fmt::Write as _;
        let targets = self.target_outcomes()?;
        let in_world: Option<Vec<&str>> = self
            .summary_value("objects_in_world")
            .and_then(|o| o.as_array())
            .map(|o| o.iter().filter_map(|v| v.as_str()).collect());
        let mut out = String::new();
        let ended = self.summary_value("outcome").and_then(|o| o.as_str());
        let steps = self.summary_value("steps");
        match (ended, steps) {
            (Some(ended), Some(steps)) => {
                let _ = writeln!(out, "episode: {ended}, {steps} steps");
            }
            // (the sensor, which ends the episode and counts its steps, runs elsewhere)
            _ if self.host.is_some() => {
                let _ = writeln!(out, "episode (its end and steps: on the sensor's host)");
            }
            (ended, steps) => {
                let steps = steps.map_or_else(|| "?".to_owned(), |s| s.to_string());
                let _ = writeln!(out, "episode: {}, {steps} steps", ended.unwrap_or("?"));
            }
        }
        // (what the world holds is known to a simulating sensor only: no column without it)
        let world = |there: &str| match in_world {
            Some(_) => format!("  {there}"),
            None => String::new(),
        };
        if targets.is_empty() {
            let _ = writeln!(out, "  no search target was chosen");
        } else {
            let _ = writeln!(
                out,
                "  {:<14} {:<8} {:>6}{}",
                "target",
                "outcome",
                "frame",
                world("in the world")
            );
        }
        for TargetOutcome {
            class,
            outcome,
            frame,
        } in &targets
        {
            let there = in_world
                .as_ref()
                .map_or("", |w| if w.contains(class) { "yes" } else { "no" });
            let _ = writeln!(out, "  {class:<14} {outcome:<8} {frame:>6}{}", world(there));
        }
        if let (Some(cut), Some(budget)) = (
            self.summary_value("decisions_cut").and_then(|c| c.as_u64()),
            self.summary_value("budget_ms").and_then(|b| b.as_f64()),
        ) {
            let decisions = self.summary_value("decisions").and_then(|d| d.as_u64());
            let of = decisions.map_or_else(String::new, |d| format!(" of {d}"));
            let after = self.summary_value("cut_settled_after").and_then(|s| s.as_u64());
            let after = after.map_or_else(String::new, |s| format!("; {s} solved on to it after the action"));
            let _ = writeln!(
                out,
                "  decisions cut at the {budget} ms budget: {cut}{of} (their action from values short of the stopping test{after})"
            );
        }
        if let Some(concepts) = self.summary_value("concepts").and_then(|c| c.as_array()) {
            let list: Vec<String> = concepts
                .iter()
                .filter_map(|c| Some(format!("{} {:.2}", c["name"].as_str()?, c["p"].as_f64()?)))
                .collect();
            if !list.is_empty() {
                let _ = writeln!(out, "  activities: {}", list.join(", "));
            }
        }
        Some(out)
    }

    /// The report as JSON, for scripts (`sarex run --json`): every stage with its state,
    /// restarts, last exit, last stats and whole summary.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "pipeline": self.pipeline,
            "outcome": self.outcome.to_string(),
            "wall_time_s": self.wall_time.as_secs_f64(),
            "prefix": self.prefix,
            "run_dir": self.run_dir,
            "stalls": self.stalls,
            "stages": self.stages.iter().map(|s| serde_json::json!({
                "name": s.name,
                "state": s.state.to_string(),
                "restarts": s.restarts,
                "recovery_ms": s.recoveries.iter().map(|d| d.as_secs_f64() * 1e3).collect::<Vec<f64>>(),
                "last_exit": s.last_exit.map(|e| describe_exit(&e)),
                "error": s.error,
                "stats": s.last_stats.map(|st| serde_json::json!({
                    "rate_hz": st.rate_hz,
                    "latency_p50_ms": st.latency_p50_ns as f64 / 1e6,
                    "latency_p99_ms": st.latency_p99_ns as f64 / 1e6,
                    "dropped": st.dropped,
                })),
                "summary": s.summary,
            })).collect::<Vec<_>>(),
            "leftovers": self.leftovers,
            "host": self.host,
            "link": self.link,
        })
    }
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "run `{}` ended: {} after {:.1} s",
            self.pipeline,
            self.outcome,
            self.wall_time.as_secs_f64()
        )?;
        if let Some(episode) = self.episode_lines() {
            write!(f, "{episode}")?;
        }
        for stall in &self.stalls {
            writeln!(f, "  {stall}")?;
        }
        let width = self.stages.iter().map(|s| s.name.len()).max().unwrap_or(0).max(5);
        writeln!(
            f,
            "  {:<width$}  {:<11} {:>8}  {:>8} {:>8} {:>8} {:>6}  last exit",
            "stage", "state", "restarts", "rate Hz", "p50 ms", "p99 ms", "drops"
        )?;
        for stage in &self.stages {
            let exit = stage
                .last_exit
                .map_or_else(|| "never ran".to_owned(), |s| describe_exit(&s));
            let stats = match (whole_run(stage, self.wall_time), stage.last_stats) {
                (Some((rate, p50, p99)), Some(st)) => {
                    format!("{rate:>8.1} {p50:>8.2} {p99:>8.2} {:>6}", st.dropped)
                }
                (None, Some(st)) => format!(
                    "{:>8.1} {:>8.2} {:>8.2} {:>6}",
                    st.rate_hz,
                    st.latency_p50_ns as f64 / 1e6,
                    st.latency_p99_ns as f64 / 1e6,
                    st.dropped
                ),
                _ => format!("{:>8} {:>8} {:>8} {:>6}", "-", "-", "-", "-"),
            };
            writeln!(
                f,
                "  {:<width$}  {:<11} {:>8}  {stats}  {exit}",
                stage.name,
                stage.state.to_string(),
                stage.restarts
            )?;
            let pad = " ".repeat(width + 4);
            if let Some(error) = &stage.error {
                writeln!(f, "{pad}error: {error}")?;
            }
            match (&stage.summary, &stage.summary_error) {
                _ if stage.state == StageState::Remote => {}
                (Some(_), _) => {}
                (None, Some(error)) => writeln!(f, "{pad}summary: {error}")?,
                (None, None) => writeln!(f, "{pad}summary: none")?,
            }
        }
        if let Some(link) = &self.link {
            write!(f, "{link}")?;
        }
        if self.run_dir_kept {
            writeln!(
                f,
                "run directory: {} (every stage's whole summary: <stage>.summary.json)",
                self.run_dir.display()
            )?;
        }
        if self.leftovers.is_empty() {
            writeln!(f, "iceoryx2 prefix {}: nothing left", self.prefix)
        } else {
            writeln!(
                f,
                "iceoryx2 prefix {}: {} entries could not be removed",
                self.prefix,
                self.leftovers.len()
            )?;
            for path in &self.leftovers {
                writeln!(f, "  {}", path.display())?;
            }
            Ok(())
        }
    }
}

/// "exit status 3", "killed by signal 9 (SIGKILL)".
pub fn describe_exit(status: &ExitStatus) -> String {
    if let Some(code) = status.code() {
        return format!("exit status {code}");
    }
    match status.signal() {
        Some(signal) => {
            let name = match signal {
                1 => " (SIGHUP)",
                2 => " (SIGINT)",
                6 => " (SIGABRT)",
                9 => " (SIGKILL)",
                11 => " (SIGSEGV)",
                13 => " (SIGPIPE)",
                15 => " (SIGTERM)",
                _ => "",
            };
            format!("killed by signal {signal}{name}")
        }
        None => format!("{status}"),
    }
}

/// A stage's whole run from its summary's counters: inputs answered per second of the run's
/// wall time, and the latency p50 and p99 (ms) of all of them (None without those counters,
/// e.g. a summary of an older stage binary, or before any answer).
fn whole_run(stage: &StageReport, wall_time: Duration) -> Option<(f64, f64, f64)> {
    let counters = stage.summary.as_ref()?.get("counters")?;
    let answered = counters.get("answered")?.as_u64()?;
    let latency = &counters["latency_ms"];
    let (p50, p99) = (latency["p50"].as_f64()?, latency["p99"].as_f64()?);
    let seconds = wall_time.as_secs_f64();
    let rate = if seconds > 0.0 {
        answered as f64 / seconds
    } else {
        0.0
    };
    Some((rate, p50, p99))
}

pub use sarex_stage_runtime::summary_path;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exits_are_described_by_code_or_signal() {
        assert_eq!(describe_exit(&ExitStatus::from_raw(3 << 8)), "exit status 3");
        assert_eq!(
            describe_exit(&ExitStatus::from_raw(9)),
            "killed by signal 9 (SIGKILL)"
        );
        assert_eq!(
            describe_exit(&ExitStatus::from_raw(15)),
            "killed by signal 15 (SIGTERM)"
        );
    }

    /// A report whose stages' summaries are `summaries` (stage name, summary JSON).
    fn report(host: Option<&str>, summaries: &[(&str, serde_json::Value)]) -> RunReport {
        let stage = |(name, summary): &(&str, serde_json::Value)| StageReport {
            name: (*name).to_owned(),
            state: StageState::Stopped,
            restarts: 0,
            recoveries: Vec::new(),
            last_exit: None,
            pids: Vec::new(),
            error: None,
            summary: summary.as_object().cloned(),
            summary_error: None,
            last_stats: None,
        };
        RunReport {
            pipeline: "p".into(),
            outcome: Outcome::EpisodeEnd,
            wall_time: Duration::ZERO,
            prefix: "sx_".into(),
            run_dir: PathBuf::new(),
            run_dir_kept: false,
            stages: summaries.iter().map(stage).collect(),
            leftovers: Vec::new(),
            stalls: Vec::new(),
            host: host.map(str::to_owned),
            link: None,
        }
    }

    #[test]
    fn the_episode_says_what_each_host_knows_and_no_question_marks() {
        let semantic = serde_json::json!({
            "targets_found": [{"class": "fork", "frame": 12}, {"class": "cup", "frame": null}],
            "concepts": [{"name": "eating", "p": 0.75}],
        });
        let sensor = serde_json::json!({
            "outcome": "all targets found", "steps": 40, "objects_in_world": ["fork"],
        });
        let one = report(
            None,
            &[("sensor", sensor.clone()), ("semantic", semantic.clone())],
        );
        let lines = one.episode_lines().unwrap();
        assert!(
            lines.starts_with("episode: all targets found, 40 steps\n"),
            "{lines}"
        );
        assert!(lines.contains("in the world"), "{lines}");
        assert!(
            lines.contains("  fork           found        12  yes\n"),
            "{lines}"
        );
        assert!(
            lines.contains("  cup            missed        -  no\n"),
            "{lines}"
        );
        assert!(lines.contains("activities: eating 0.75"), "{lines}");
        assert!(!lines.contains("budget"), "no decision was cut: {lines}");
        assert_eq!(
            one.episode_brief().as_deref(),
            Some("all targets found, 40 steps: fork found 12, cup missed")
        );
        let declared = serde_json::json!({
            "targets_found": [{"class": "cup", "frame": null}],
            "absent": [{"class": "cup", "frame": 33}],
        });
        let brief = |semantic: serde_json::Value| {
            report(None, &[("sensor", sensor.clone()), ("semantic", semantic)]).episode_brief()
        };
        assert_eq!(
            brief(declared).as_deref(),
            Some("all targets found, 40 steps: cup absent 33")
        );
        assert_eq!(
            brief(serde_json::json!({"targets_found": []})).as_deref(),
            Some("all targets found, 40 steps: no search target chosen")
        );
        assert_eq!(brief(serde_json::json!({})), None);
        let policy = serde_json::json!({"decisions": 40, "decisions_cut": 3, "budget_ms": 2.5, "cut_settled_after": 2});
        let cut = report(
            None,
            &[
                ("sensor", sensor.clone()),
                ("semantic", semantic.clone()),
                ("policy", policy),
            ],
        );
        let lines = cut.episode_lines().unwrap();
        assert!(
            lines.contains("  decisions cut at the 2.5 ms budget: 3 of 40 ("),
            "{lines}"
        );
        assert!(lines.contains("; 2 solved on to it after the action)"), "{lines}");
        // A host without the sensor (the workstation of a split pipeline): no world column,
        // the end left to the sensor's host, and nothing shown as `?`.
        let workstation = report(Some("workstation"), &[("semantic", semantic)]);
        let lines = workstation.episode_lines().unwrap();
        assert!(
            lines.starts_with("episode (its end and steps: on the sensor's host)\n"),
            "{lines}"
        );
        assert!(!lines.contains('?') && !lines.contains("in the world"), "{lines}");
        assert!(lines.contains("  fork           found        12\n"), "{lines}");
    }

    /// The table's rate and latency are the stage's whole run (its summary's counters over
    /// the run's wall time), not its last stats period, which at the end of a run may hold
    /// nothing; without those counters, the last period's.
    #[test]
    fn the_stage_table_shows_the_whole_run() {
        let counters =
            serde_json::json!({"counters": {"answered": 300, "latency_ms": {"p50": 2.5, "p99": 4.0}}});
        let mut run = report(None, &[("sensor", counters), ("policy", serde_json::json!({}))]);
        run.wall_time = Duration::from_secs(10);
        let last = sarex_ipc_types::StageStats {
            rate_hz: 0.0,
            latency_p50_ns: 0,
            latency_p99_ns: 0,
            dropped: 2,
            ..Default::default()
        };
        let period = sarex_ipc_types::StageStats {
            rate_hz: 12.5,
            latency_p50_ns: 1_500_000,
            latency_p99_ns: 3_000_000,
            ..last
        };
        (run.stages[0].last_stats, run.stages[1].last_stats) = (Some(last), Some(period));
        let text = run.to_string();
        let row = |name: &str| {
            text.lines()
                .find(|l| l.trim_start().starts_with(name))
                .unwrap()
                .to_owned()
        };
        assert!(
            row("sensor").contains("    30.0     2.50     4.00      2  "),
            "{text}"
        );
        assert!(
            row("policy").contains("    12.5     1.50     3.00      2  "),
            "{text}"
        );
    }

    #[test]
    fn outcomes_that_count_as_success() {
        assert!(Outcome::EpisodeEnd.is_success());
        assert!(Outcome::StepBudget.is_success());
        assert!(!Outcome::WallTime.is_success());
        assert!(!Outcome::Interrupted.is_success());
        assert!(!Outcome::StageFailed { stage: "a".into() }.is_success());
        assert_eq!(
            Outcome::StageFailed { stage: "a".into() }.to_string(),
            "stage `a` failed"
        );
    }
}
