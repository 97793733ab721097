//! The launcher's supervision (`sarex_pipeline::launch`): restart policies, backoff, stopping,
//! cleanup, on pipelines of fake stages.
//!
//! Each test writes a pipeline of `sarex-fake-stage` processes (their behaviour in
//! `<stage>.fake.toml` beside the pipeline file), runs it on a thread, steers it through files
//! in the run directory, and checks the report. Waits are bounded by timeouts; no test asserts
//! how long anything took, only lower bounds where a delay is the point (backoff).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sarex_pipeline::launch::{clean_stale_resources, prefixed_entries, unique_prefix};
use sarex_pipeline::{LaunchOptions, Outcome, Pipeline, RunReport, StageState, StatusMode};

const FAKE: &str = env!("CARGO_BIN_EXE_sarex-fake-stage");
/// Bound on every wait in these tests.
const TIMEOUT: Duration = Duration::from_secs(30);

/// One fake stage: its name, kind (`sensor-bridge` makes it the source), extra stage keys and
/// its behaviour file.
struct Fake<'a> {
    name: &'a str,
    source: bool,
    keys: &'a str,
    behaviour: &'a str,
}

fn source(behaviour: &'static str) -> Fake<'static> {
    Fake {
        name: "sensor",
        source: true,
        keys: "",
        behaviour,
    }
}

fn stage<'a>(name: &'a str, keys: &'a str, behaviour: &'a str) -> Fake<'a> {
    Fake {
        name,
        source: false,
        keys,
        behaviour,
    }
}

/// A pipeline directory and a run directory.
struct Setup {
    _dir: tempfile::TempDir,
    pipeline: Pipeline,
    run_dir: PathBuf,
}

impl Setup {
    fn new(stages: &[Fake<'_>]) -> Setup {
        let dir = tempfile::tempdir().unwrap();
        let mut text = String::from("[pipeline]\nname = \"fake\"\nwall_time_s = 60\n");
        for fake in stages {
            let kind = if fake.source { "sensor-bridge" } else { "fake" };
            text.push_str(&format!(
                "\n[stages.{}]\nkind = \"{kind}\"\nbinary = \"{FAKE}\"\n",
                fake.name
            ));
            if !fake.source {
                text.push_str("outputs = { out = \"test/Thing/v1\" }\n");
            }
            text.push_str(fake.keys);
            text.push('\n');
            if fake.source {
                // (a lockstep source would need an `action` input: the fakes have none)
                text.push_str(&format!("[stages.{}.params]\nclock = \"realtime\"\n", fake.name));
            }
            std::fs::write(
                dir.path().join(format!("{}.fake.toml", fake.name)),
                fake.behaviour,
            )
            .unwrap();
        }
        let path = dir.path().join("fake.toml");
        std::fs::write(&path, &text).unwrap();
        let pipeline = sarex_pipeline::load(&path).unwrap_or_else(|d| panic!("{d}\n{text}"));
        let run_dir = dir.path().join("run");
        Setup {
            _dir: dir,
            pipeline,
            run_dir,
        }
    }

    fn options(&self) -> LaunchOptions {
        let mut options = LaunchOptions::new("/nonexistent/sarex");
        options.status = StatusMode::Quiet;
        options.run_dir = Some(self.run_dir.clone());
        options.grace = Duration::from_secs(2);
        // (most fake stages publish no stats: the source would wait for them in vain)
        options.source_wait = Duration::ZERO;
        options
    }

    fn launch(&self, options: LaunchOptions) -> JoinHandle<RunReport> {
        let pipeline = self.pipeline.clone();
        std::thread::spawn(move || sarex_pipeline::launch(&pipeline, &options).expect("launch"))
    }

    fn file(&self, name: &str) -> PathBuf {
        self.run_dir.join(name)
    }

    /// The pids of every start of `stage` so far.
    fn starts(&self, stage: &str) -> Vec<u32> {
        std::fs::read_to_string(self.file(&format!("{stage}.starts")))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.split_whitespace().next()?.parse().ok())
            .collect()
    }

    /// Start times (Unix ns) of every start of `stage`.
    fn start_times(&self, stage: &str) -> Vec<u128> {
        std::fs::read_to_string(self.file(&format!("{stage}.starts")))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
            .collect()
    }

    fn wait_for_starts(&self, stage: &str, n: usize) {
        wait_until(&format!("{n} starts of `{stage}`"), || {
            self.starts(stage).len() >= n
        });
    }

    /// Tells the fake stages with `exit_when = "done"` to exit.
    fn done(&self) {
        std::fs::write(self.file("done"), "").unwrap();
    }
}

fn wait_until(what: &str, mut condition: impl FnMut() -> bool) {
    let deadline = Instant::now() + TIMEOUT;
    while !condition() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn join(handle: JoinHandle<RunReport>) -> RunReport {
    let deadline = Instant::now() + TIMEOUT * 2;
    while !handle.is_finished() {
        assert!(Instant::now() < deadline, "the run did not end");
        std::thread::sleep(Duration::from_millis(10));
    }
    let report = handle.join().expect("launch thread");
    assert_clean(&report);
    report
}

/// No process of the run is left (not even a zombie), and nothing under its prefix.
fn assert_clean(report: &RunReport) {
    for stage in &report.stages {
        for pid in &stage.pids {
            assert!(
                !Path::new(&format!("/proc/{pid}")).exists(),
                "process {pid} of `{}` is still there",
                stage.name
            );
        }
    }
    assert!(report.leftovers.is_empty(), "{:?}", report.leftovers);
    assert!(
        prefixed_entries(&report.prefix).is_empty(),
        "{:?}",
        prefixed_entries(&report.prefix)
    );
}

fn stage_report<'r>(report: &'r RunReport, name: &str) -> &'r sarex_pipeline::StageReport {
    report.stages.iter().find(|s| s.name == name).unwrap()
}

fn code(report: &RunReport, name: &str) -> Option<i32> {
    stage_report(report, name).last_exit.and_then(|s| s.code())
}

fn signal(report: &RunReport, name: &str) -> Option<i32> {
    use std::os::unix::process::ExitStatusExt;
    stage_report(report, name).last_exit.and_then(|s| s.signal())
}

#[test]
fn on_failure_restarts_a_stage_after_a_non_zero_exit() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage(
            "crashy",
            "restart = \"on-failure\"\nbackoff_ms = 10",
            "crash_runs = 1\ncrash_code = 3",
        ),
    ]);
    let run = setup.launch(setup.options());
    setup.wait_for_starts("crashy", 2);
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    assert!(report.outcome.is_success());
    let crashy = stage_report(&report, "crashy");
    assert_eq!(crashy.restarts, 1);
    assert_eq!(crashy.pids, setup.starts("crashy"));
    assert_eq!(crashy.state, StageState::Stopped);
    assert_eq!(
        code(&report, "crashy"),
        Some(0),
        "the second run stopped cleanly on SIGTERM"
    );
    assert_eq!(stage_report(&report, "sensor").state, StageState::Exited);
    assert_eq!(code(&report, "sensor"), Some(0));
}

#[test]
fn on_failure_restarts_a_stage_killed_by_a_signal() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage("worker", "restart = \"on-failure\"\nbackoff_ms = 10", ""),
    ]);
    let run = setup.launch(setup.options());
    setup.wait_for_starts("worker", 1);
    let pid_file = setup.file("worker.pid");
    wait_until("worker.pid", || pid_file.exists());
    let first: i32 = std::fs::read_to_string(&pid_file)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    rustix::process::kill_process(
        rustix::process::Pid::from_raw(first).unwrap(),
        rustix::process::Signal::KILL,
    )
    .unwrap();
    setup.wait_for_starts("worker", 2);
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    let worker = stage_report(&report, "worker");
    assert_eq!(worker.restarts, 1);
    assert_eq!(worker.pids.len(), 2);
    assert_eq!(worker.pids[0], first as u32);
}

#[test]
fn a_failure_under_the_never_policy_fails_the_run() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage("crashy", "restart = \"never\"", "crash_runs = 1\ncrash_code = 7"),
    ]);
    let report = join(setup.launch(setup.options()));
    assert_eq!(
        report.outcome,
        Outcome::StageFailed {
            stage: "crashy".into()
        }
    );
    assert!(!report.outcome.is_success());
    assert_eq!(stage_report(&report, "crashy").state, StageState::Failed);
    assert_eq!(stage_report(&report, "crashy").restarts, 0);
    assert_eq!(code(&report, "crashy"), Some(7));
    // the source was stopped, not left running (or, as it starts once the others have
    // reported running, never started)
    let sensor = stage_report(&report, "sensor").state;
    assert!(
        matches!(sensor, StageState::Stopped | StageState::NotStarted),
        "{sensor:?}"
    );
    assert!(report.to_string().contains("stage `crashy` failed"), "{report}");
}

#[test]
fn always_restarts_after_a_clean_exit_and_on_failure_does_not() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage(
            "looper",
            "restart = \"always\"\nbackoff_ms = 10",
            "crash_runs = 1\ncrash_code = 0",
        ),
        stage(
            "oneshot",
            "restart = \"on-failure\"\nbackoff_ms = 10",
            "crash_runs = 1\ncrash_code = 0",
        ),
    ]);
    let run = setup.launch(setup.options());
    setup.wait_for_starts("looper", 2);
    setup.wait_for_starts("oneshot", 1);
    wait_until("oneshot to exit", || {
        setup
            .starts("oneshot")
            .first()
            .is_some_and(|pid| !Path::new(&format!("/proc/{pid}")).exists())
    });
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    assert_eq!(stage_report(&report, "looper").restarts, 1);
    let oneshot = stage_report(&report, "oneshot");
    assert_eq!((oneshot.restarts, oneshot.state), (0, StageState::Exited));
    assert_eq!(setup.starts("oneshot").len(), 1);
}

#[test]
fn exhausted_restarts_fail_the_run_after_doubling_backoffs() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage(
            "crashy",
            "restart = \"on-failure\"\nmax_restarts = 2\nbackoff_ms = 100",
            "crash_runs = 100\ncrash_after_ms = 0",
        ),
    ]);
    let report = join(setup.launch(setup.options()));
    assert_eq!(
        report.outcome,
        Outcome::StageFailed {
            stage: "crashy".into()
        }
    );
    let crashy = stage_report(&report, "crashy");
    assert_eq!(crashy.restarts, 2);
    assert_eq!(crashy.pids.len(), 3);
    let times = setup.start_times("crashy");
    assert_eq!(times.len(), 3);
    // each restart waits at least its backoff: 100 ms, then 200 ms
    let gaps: Vec<u128> = times.windows(2).map(|w| (w[1] - w[0]) / 1_000_000).collect();
    assert!(gaps[0] >= 100, "{gaps:?}");
    assert!(gaps[1] >= 200, "{gaps:?}");
}

#[test]
fn stopping_escalates_to_sigkill_for_a_stage_that_ignores_sigterm() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage("stubborn", "", "ignore_sigterm = true"),
        stage("polite", "", ""),
    ]);
    let mut options = setup.options();
    options.grace = Duration::from_millis(300);
    let run = setup.launch(options);
    setup.wait_for_starts("stubborn", 1);
    setup.wait_for_starts("polite", 1);
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    assert_eq!(signal(&report, "stubborn"), Some(9), "{report}");
    assert_eq!(stage_report(&report, "stubborn").state, StageState::Stopped);
    assert_eq!(code(&report, "polite"), Some(0), "SIGTERM was enough");
}

#[test]
fn the_interrupt_flag_stops_the_run() {
    let setup = Setup::new(&[source(""), stage("worker", "", "")]);
    let flag = Arc::new(AtomicBool::new(false));
    let mut options = setup.options();
    options.interrupt = Some(flag.clone());
    let run = setup.launch(options);
    setup.wait_for_starts("sensor", 1);
    setup.wait_for_starts("worker", 1);
    flag.store(true, Ordering::SeqCst);
    let report = join(run);
    assert_eq!(report.outcome, Outcome::Interrupted);
    assert!(!report.outcome.is_success());
    for stage in &report.stages {
        assert_eq!(stage.state, StageState::Stopped, "{}", stage.name);
    }
}

#[test]
fn the_wall_time_limit_stops_the_run() {
    let setup = Setup::new(&[source(""), stage("worker", "", "")]);
    let mut options = setup.options();
    options.wall_time = Some(Duration::from_millis(500));
    let report = join(setup.launch(options));
    assert_eq!(report.outcome, Outcome::WallTime);
}

#[test]
fn summaries_are_read_and_the_step_budget_is_recognised() {
    let setup = Setup::new(&[
        source(
            "exit_when = \"done\"\nsummary = { steps = 5, detected = [\"cup\", \"plate\"], extra = 1, outcome = \"step budget\", objects_in_world = [\"cup\"] }",
        ),
        stage(
            "worker",
            "",
            "summary = { latency_ms = 3.5, targets_found = [{ class = \"cup\", frame = 3 }, { class = \"fork\" }, { class = \"pen\" }], absent = [{ class = \"fork\", frame = 4 }], concepts = [{ name = \"eating\", p = 0.75 }] }",
        ),
        stage("silent", "", ""),
    ]);
    let mut options = setup.options();
    options.max_steps = Some(5);
    let run = setup.launch(options);
    setup.wait_for_starts("worker", 1);
    setup.wait_for_starts("silent", 1);
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::StepBudget);
    assert!(report.outcome.is_success());
    let sensor = stage_report(&report, "sensor").summary.as_ref().unwrap();
    assert_eq!(sensor["steps"], 5);
    assert_eq!(sensor["detected"], serde_json::json!(["cup", "plate"]));
    assert!(stage_report(&report, "silent").summary.is_none());
    let text = report.to_string();
    // A person's table: the episode's targets with their outcome and frame, the activities,
    // one line per stage; the whole summaries only in the JSON.
    for expected in [
        "run `fake` ended: step budget",
        "episode: step budget, 5 steps",
        "  cup            found         3  yes",
        "  fork           absent        4  no",
        "  pen            missed        -  no",
        "  activities: eating 0.75",
        "summary: none",
    ] {
        assert!(text.contains(expected), "`{expected}` not in\n{text}");
    }
    assert!(!text.contains("extra"), "no dump of summary keys:\n{text}");
    let json = report.to_json();
    assert_eq!(json["stages"][0]["summary"]["extra"], 1, "{json}");
    assert_eq!(json["stages"][1]["restarts"], 0, "{json}");
}

#[test]
fn each_stage_s_stats_topic_is_read() {
    let setup = Setup::new(&[
        source("exit_when = \"done\""),
        stage("worker", "", "publish_stats = true"),
    ]);
    let run = setup.launch(setup.options());
    let marker = setup.file("worker.stats-sent");
    wait_until("three stats samples", || marker.exists());
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    let stats = stage_report(&report, "worker").last_stats.expect("stats arrived");
    assert_eq!((stats.stage, stats.state, stats.rate_hz), (1, 1, 10.0));
    assert_eq!(
        (stats.latency_p50_ns, stats.latency_p99_ns),
        (1_000_000, 2_000_000)
    );
    assert!(stats.dropped >= 1);
    assert!(stage_report(&report, "sensor").last_stats.is_none());
    assert!(
        report.to_string().contains("    10.0     1.00     2.00"),
        "{report}"
    );
}

#[test]
fn the_episode_ends_at_the_source_s_clean_exit_without_the_step_budget() {
    let setup = Setup::new(&[
        source("exit_after_ms = 50\nsummary = { steps = 3 }"),
        stage("worker", "", ""),
    ]);
    let report = join(setup.launch(setup.options()));
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
}

#[test]
fn a_stage_that_cannot_be_started_fails_the_run_and_the_others_are_stopped() {
    // a built-in kind without `binary` runs the stage executable, which does not exist here
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "[pipeline]\nname = \"x\"\n\
         [stages.first]\nkind = \"fake\"\nbinary = \"{FAKE}\"\n\
         outputs = {{ a = \"sarex/DepthFrame/v1\", b = \"sarex/SegmentationFrame/v1\" }}\n\
         [stages.second]\nkind = \"segmentation-adapter\"\n\
         [stages.second.inputs]\ndepth = \"first.a\"\nsegmentation = \"first.b\"\n"
    );
    let path = dir.path().join("p.toml");
    std::fs::write(&path, &text).unwrap();
    let pipeline = sarex_pipeline::load(&path).unwrap_or_else(|d| panic!("{d}"));
    let mut options = LaunchOptions::new("/nonexistent/sarex");
    options.status = StatusMode::Quiet;
    let report = sarex_pipeline::launch(&pipeline, &options).unwrap();
    assert_clean(&report);
    assert_eq!(
        report.outcome,
        Outcome::StageFailed {
            stage: "second".into()
        }
    );
    let second = stage_report(&report, "second");
    assert!(
        second
            .error
            .as_deref()
            .unwrap_or("")
            .contains("/nonexistent/sarex"),
        "{report}"
    );
    assert_eq!(stage_report(&report, "first").state, StageState::Stopped);
    assert!(!report.run_dir.exists(), "the temporary run directory is removed");
}

#[test]
fn two_launches_side_by_side_use_distinct_prefixes() {
    let a = Setup::new(&[source("exit_when = \"done\""), stage("worker", "", "")]);
    let b = Setup::new(&[source("exit_when = \"done\""), stage("worker", "", "")]);
    let run_a = a.launch(a.options());
    let run_b = b.launch(b.options());
    a.wait_for_starts("worker", 1);
    b.wait_for_starts("worker", 1);
    a.done();
    b.done();
    let (a, b) = (join(run_a), join(run_b));
    assert_eq!(
        (&a.outcome, &b.outcome),
        (&Outcome::EpisodeEnd, &Outcome::EpisodeEnd)
    );
    assert_ne!(a.prefix, b.prefix);
    assert!(
        a.prefix.starts_with(&format!("sx{}_", std::process::id())),
        "{}",
        a.prefix
    );
}

#[test]
fn stale_resources_of_a_dead_launcher_are_removed_and_live_ones_kept() {
    // No pid can exceed 2^22, the largest pid_max: this launcher is certainly dead.
    let dead = format!(
        "sx{}_{}_",
        4_194_305 + std::process::id() % 1000,
        std::process::id() % 1000
    );
    let live = unique_prefix();
    let shm = PathBuf::from("/dev/shm");
    let service_dir = PathBuf::from("/tmp/iceoryx2/services");
    std::fs::create_dir_all(&service_dir).unwrap();
    let dead_files = [
        shm.join(format!("{dead}0123.dynamic")),
        service_dir.join(format!("{dead}4567.service")),
    ];
    let live_file = shm.join(format!("{live}keep"));
    for path in dead_files.iter().chain([&live_file]) {
        std::fs::write(path, "").unwrap();
    }
    let report = clean_stale_resources();
    let live_kept = live_file.exists();
    let _ = std::fs::remove_file(&live_file);
    assert!(report.stale_prefixes.contains(&dead), "{report:?}");
    for path in &dead_files {
        assert!(!path.exists(), "{} was left", path.display());
    }
    assert!(prefixed_entries(&dead).is_empty());
    assert!(live_kept, "a prefix of a live launcher must not be touched");
}

#[test]
fn the_source_starts_once_the_other_stages_report_running() {
    let setup = Setup::new(&[
        source("exit_after_ms = 100"),
        // (later than the second after which a stage counts as running without stats)
        stage("slow", "", "publish_stats = true\nstats_after_ms = 1300"),
    ]);
    let mut options = setup.options();
    options.source_wait = Duration::from_secs(30);
    let report = join(setup.launch(options));
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    let (slow, sensor) = (setup.start_times("slow")[0], setup.start_times("sensor")[0]);
    let after_ms = (sensor as i128 - slow as i128) / 1_000_000;
    assert!(
        after_ms >= 1300,
        "the source started {after_ms} ms after `slow`, before its first stats"
    );
    assert!(
        after_ms < 15_000,
        "the source waited {after_ms} ms: the stats were missed"
    );
}

#[test]
fn the_source_waits_at_most_source_wait_for_a_stage_that_never_reports() {
    let setup = Setup::new(&[source("exit_after_ms = 100"), stage("mute", "", "")]);
    let mut options = setup.options();
    options.source_wait = Duration::from_millis(300);
    let report = join(setup.launch(options));
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    let (mute, sensor) = (setup.start_times("mute")[0], setup.start_times("sensor")[0]);
    assert!(sensor >= mute + 300_000_000, "the source did not wait");
}

/// A stage that takes samples and publishes nothing for the watchdog's time is named as the one
/// holding the pipeline; the run goes on, and the report keeps what was said.
#[test]
fn the_watchdog_names_the_stage_that_holds_a_stalled_pipeline() {
    let setup = Setup::new(&[
        source("exit_when = \"done\"\npublish_stats = true"),
        stage("worker", "", "publish_stats = true\nstall_after_stats = 3"),
    ]);
    let mut options = setup.options();
    options.stall_after = Some(Duration::from_millis(600));
    let run = setup.launch(options);
    // (the worker's stats stop growing after 3, at ~300 ms; the source's never grow past 0…)
    std::thread::sleep(Duration::from_millis(2_500));
    setup.done();
    let report = join(run);
    assert_eq!(report.outcome, Outcome::EpisodeEnd);
    let said = report.stalls.join("\n");
    assert!(
        said.contains("stalled: no sample from") && said.contains("`worker`"),
        "{said}"
    );
    assert!(said.contains("held at `worker`: it took"), "{said}");
    assert!(report.to_string().contains("held at `worker`"), "{report}");
}
