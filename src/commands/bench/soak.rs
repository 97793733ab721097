//! `sarex bench soak`: `pipelines/realtime.toml` at its own 30 Hz for `--minutes`, sampled
//! every `--every` seconds by a [`SoakHook`]; the table, the verdict against the bounds of
//! [`SoakCriterion`] and a plot.
//!
//! So that one episode lasts the whole soak, the value map never declares a target absent
//! (`valuemap.absent_below = 0`): the run's seed has a target that is not in the world, so
//! the robot searches for it until the wall time, the whole pipeline at work every frame.

use std::path::Path;
use std::time::Duration;

use anyhow::Context as _;
use sarex_attach::SoakHook;
use sarex_pipeline::{LaunchOptions, Outcome, ParamOverride, StatusMode};
use sarex_profile::soak::{SoakCriterion, SoakSample, SoakTable, SoakVerdict, judge, plot};

use crate::cli::BenchArgs;

/// `sarex bench soak --minutes M --every S --plot FILE [--json]`, or `--from FILE` for an
/// earlier soak's figures.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    if let Some(saved) = &args.from {
        return from_saved(saved, &args.plot);
    }
    anyhow::ensure!(
        args.minutes.is_finite() && args.minutes > 0.0 && args.minutes <= 7.0 * 24.0 * 60.0,
        "--minutes must be above 0 and at most a week (10080), not {}",
        args.minutes
    );
    anyhow::ensure!(
        args.every.is_finite() && args.every >= 1.0 && args.every <= args.minutes * 60.0 / 2.0,
        "--every must be at least 1 s and at most half the soak ({:.0} s), so there are two samples to compare, not {}",
        args.minutes * 30.0,
        args.every
    );
    sarex_profile::canvas::check_path(&args.plot)?;
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/realtime.toml");
    let pipeline = super::pipeline::load(&file, &[])?;
    let dir = fresh_run_dir()?;
    let mut options = LaunchOptions::new(std::env::current_exe()?);
    options.status = StatusMode::Quiet;
    options.run_dir = Some(dir.clone());
    options.max_steps = Some(u64::MAX / 2);
    // (a little past the last sample, so that it is taken while the stages run)
    options.wall_time = Some(Duration::from_secs_f64(args.minutes * 60.0 + 2.0));
    options.overrides.push(ParamOverride {
        stage: "valuemap".into(),
        key: "absent_below".into(),
        value: toml::Value::Float(0.0),
    });
    println!(
        "\n## Soak: {} at 30 Hz for {} min, sampled every {} s\n",
        file.display(),
        args.minutes,
        args.every
    );
    let mut hook = SoakHook::new(Duration::from_secs_f64(args.every));
    let run = sarex_pipeline::launch_with(&pipeline, &options, &mut hook);
    let _ = std::fs::remove_dir_all(&dir);
    let run = run?;
    let samples = hook.samples()?;
    let title = format!(
        "soak: realtime pipeline, 30 Hz, {} min, {}",
        args.minutes,
        super::machine()
    );
    let verdict = report(&samples, &title, &args.plot)?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "soak": { "title": title, "samples": samples, "verdict": verdict, "run": run.to_json() } })
        );
    }
    anyhow::ensure!(
        run.outcome == Outcome::WallTime,
        "the soak's run ended before its time: {}",
        run.outcome
    );
    anyhow::ensure!(
        run.leftovers.is_empty(),
        "the run left shared memory behind: {:?}",
        run.leftovers
    );
    verdict_said(&verdict)
}

/// The table, the verdict's lines and the plot of `samples`; the verdict.
fn report(samples: &[SoakSample], title: &str, plot_path: &Path) -> anyhow::Result<SoakVerdict> {
    print!("{}", SoakTable(samples));
    let verdict = judge(samples, SoakCriterion::default());
    println!();
    for (stage, growth) in &verdict.rss_growth {
        match growth {
            Some(g) => println!(
                "{stage}: resident memory {:+.3} % from the first sample to the last",
                g * 100.0
            ),
            None => println!("{stage}: restarted, not compared"),
        }
    }
    println!(
        "end-to-end p99 over each interval: median {:.2} ms, farthest {:.1} % from it; {} lost; fds {:+}; shared memory {:+} bytes",
        verdict.p99_median_ns as f64 / 1e6,
        verdict.p99_spread * 100.0,
        verdict.dropped,
        verdict.fds_growth,
        verdict.shm_growth
    );
    plot(samples, title, plot_path)?;
    println!("plot: {}", plot_path.display());
    Ok(verdict)
}

fn verdict_said(verdict: &SoakVerdict) -> anyhow::Result<()> {
    if !verdict.passed() {
        anyhow::bail!("the soak did not hold: {}", verdict.failures.join("; "));
    }
    println!("verdict: held (resident and shared memory < 1 % growth, no loss, p99 within 20 %)");
    Ok(())
}

/// `--from FILE`: the figures of an earlier soak, from the JSON line its `--json` printed.
fn from_saved(saved: &Path, plot_path: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(saved).with_context(|| format!("cannot read {}", saved.display()))?;
    let line = text
        .lines()
        .find(|l| l.starts_with("{\"soak\""))
        .with_context(|| {
            format!(
                "{}: no `{{\"soak\": ...}}` line (the output of `sarex bench soak --json`)",
                saved.display()
            )
        })?;
    let doc: serde_json::Value =
        serde_json::from_str(line).with_context(|| format!("{}: the soak line", saved.display()))?;
    let samples: Vec<SoakSample> = serde_json::from_value(doc["soak"]["samples"].clone())
        .with_context(|| format!("{}: the soak's samples", saved.display()))?;
    let title = doc["soak"]["title"].as_str().map_or_else(
        || format!("soak, redrawn from {}", saved.display()),
        str::to_owned,
    );
    let verdict = report(&samples, &title, plot_path)?;
    verdict_said(&verdict)
}

/// A fresh run directory under the temporary directory.
fn fresh_run_dir() -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("sarex-bench-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
