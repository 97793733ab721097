//! `sarex bench pipeline --zenoh`: the 30 Hz pipeline split over two hosts against the same
//! pipeline on one, alternating.
//!
//! The one-host run is `pipelines/realtime.toml` as `sarex bench pipeline` runs it; the split
//! run is `pipelines/realtime-two-hosts.toml` (the same stages and parameters, placed as
//! `two-hosts.toml` places the default loop): this process runs host `robot` (sensor bridge
//! and policy) profiled in process, linked by a [`ZenohLink`], and a child `sarex run --host
//! workstation` runs the adapter, semantic inference and the value maps. End-to-end latency is
//! the robot's (its sensor's frame to its policy's action, through the workstation and back).

use std::path::Path;
use std::process::{Command, Stdio};

use sarex_attach::ProfileHook;
use sarex_link::ZenohLink;
use sarex_pipeline::{ParamOverride, Pipeline};

use super::pipeline::{Trial, bench_options, evaluate, ms, trial, verdict};

/// The host this process runs (the source's), and the child's.
const HERE: &str = "robot";
const THERE: &str = "workstation";

/// How long each host waits for the other.
const WAIT_FOR_HOSTS_S: f64 = 30.0;

/// One run of the split pipeline for `max_steps` (the file's when `None`); `two` has `sets`
/// in its parameters already, and the other host's run is given them.
fn split_trial(
    two: &Pipeline,
    sets: &[ParamOverride],
    rate_hz: f64,
    max_steps: Option<u64>,
    run_dir: &Path,
) -> anyhow::Result<Trial> {
    std::fs::create_dir_all(run_dir)?;
    let log = run_dir.join(format!("{THERE}.log"));
    let mut child = Command::new(std::env::current_exe()?);
    child
        .arg("run")
        .arg(&two.path)
        .args(["--host", THERE, "--headless", "--wait-for-hosts"])
        .arg(WAIT_FOR_HOSTS_S.to_string())
        .arg("--run-dir")
        .arg(run_dir.join(THERE));
    if let Some(steps) = max_steps {
        child.args(["--max-steps", &steps.to_string()]);
    }
    for s in sets {
        child.arg("--set").arg(s.to_string());
    }
    let out = std::fs::File::create(&log)?;
    let mut child = ChildGuard(
        child
            .stdin(Stdio::null())
            .stdout(out.try_clone()?)
            .stderr(out)
            .spawn()?,
    );
    let mut options = bench_options(&run_dir.join(HERE), max_steps)?;
    options.host = Some(HERE.to_owned());
    options.wait_for_hosts = std::time::Duration::from_secs_f64(WAIT_FOR_HOSTS_S);
    let mut link = ZenohLink::new(two, HERE).map_err(anyhow::Error::msg)?;
    let mut hook = ProfileHook::default();
    let run = sarex_pipeline::launch::launch_linked(two, &options, &mut hook, Some(&mut link));
    let status = child.wait_within(std::time::Duration::from_secs(30))?;
    let tail = || {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    };
    let run = run.map_err(|e| anyhow::anyhow!("host `{HERE}`: {e}\nhost `{THERE}` said:\n{}", tail()))?;
    anyhow::ensure!(
        status.success(),
        "host `{THERE}` ended with {status}:\n{}",
        tail()
    );
    evaluate(run, hook, rate_hz)
}

/// A child process killed (if still running) and reaped when dropped.
struct ChildGuard(std::process::Child);

impl ChildGuard {
    /// Waits for the child to exit by itself, up to `limit`.
    fn wait_within(&mut self, limit: std::time::Duration) -> anyhow::Result<std::process::ExitStatus> {
        let until = std::time::Instant::now() + limit;
        loop {
            if let Some(status) = self.0.try_wait()? {
                return Ok(status);
            }
            anyhow::ensure!(
                std::time::Instant::now() < until,
                "host `{THERE}` did not end within {limit:?} of host `{HERE}`"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// The link's figures for the bridged topics of a split run, as `topic p50/p99 ms` pairs.
fn link_latency(t: &Trial) -> String {
    let Some(link) = &t.run.link else {
        return "–".into();
    };
    let rows: Vec<String> = link
        .topics
        .iter()
        .filter_map(|topic| {
            let [p50, p99, _] = topic.added_latency_ns?;
            Some(format!("{} {} / {}", topic.topic, ms(p50), ms(p99)))
        })
        .collect();
    rows.join("; ")
}

fn lost_on_link(t: &Trial) -> u64 {
    t.run.link.as_ref().map_or(0, |l| {
        l.topics.iter().map(|t| t.lost_on_link + t.lost_before_link).sum()
    })
}

/// The one-host and the split run, alternating, `pairs` times each, `sets` over both files'
/// parameters; a table and, with `json`, one JSON line.
pub fn compare(
    one: &Pipeline,
    sets: &[ParamOverride],
    rate_hz: f64,
    quick: bool,
    json: bool,
    dir: &Path,
) -> anyhow::Result<()> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/realtime-two-hosts.toml");
    let two = super::pipeline::load(&file, sets)?;
    let steps = quick.then_some(super::pipeline::QUICK_STEPS);
    let pairs = if quick { 1 } else { 2 };
    println!(
        "\n## The 30 Hz pipeline on one host and split over two (Zenoh on loopback), sensor frame to action, the whole run{}\n",
        super::pipeline::quick_note(quick)
    );
    println!(
        "| run | hosts | frames | e2e p50 ms | p99 | max | late | dropped | lost on the link | link's added latency p50 / p99 ms | verdict |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for pair in 0..pairs {
        for split in [false, true] {
            let run_dir = dir.join(format!("split-{pair}-{}", if split { "two" } else { "one" }));
            let t = match split {
                false => trial(one, rate_hz, None, steps, &run_dir)?,
                true => split_trial(&two, sets, rate_hz, steps, &run_dir)?,
            };
            let (f, e) = (&t.figures, &t.figures.end_to_end);
            println!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                pair + 1,
                if split { "two (robot + workstation)" } else { "one" },
                f.frames,
                ms(e.p50_ns),
                ms(e.p99_ns),
                ms(e.max_ns),
                f.late,
                f.stage_dropped + f.tap_dropped,
                if split {
                    lost_on_link(&t).to_string()
                } else {
                    "–".into()
                },
                if split { link_latency(&t) } else { "–".into() },
                verdict(&t.failures)
            );
            rows.push(serde_json::json!({
                "pair": pair,
                "hosts": if split { 2 } else { 1 },
                "trial": super::pipeline::trial_json(&t),
                "link": t.run.link,
            }));
        }
    }
    if json {
        println!("{}", serde_json::json!({ "pipeline_two_hosts": rows }));
    }
    Ok(())
}
