//! `sarex eval irl` and `sarex eval explore`.

use std::fmt::Write as _;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use sarex_core::generate::demos::{self, DemoSpec, IrlProblem, ProblemSpec};
use sarex_core::generate::world::WorldSpec;
use sarex_core::irl::{self, Learner, LearnerSettings};
use sarex_core::mdp::ValueIteration;

use crate::cli::{EvalExploreArgs, EvalIrlArgs};
use crate::files;

#[derive(Default, Clone)]
struct Mean {
    evd: f64,
    agreement: f64,
    cosine: f64,
    seconds: f64,
    solves: f64,
    n: usize,
}

/// Evaluates the three learners for each demonstration count, averaged over problems.
pub fn irl(args: &EvalIrlArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.problems > 0, "--problems must be at least 1");
    anyhow::ensure!(
        !args.demos.is_empty() && !args.demos.contains(&0),
        "--demos counts must be at least 1"
    );
    let most = *args.demos.iter().max().unwrap_or(&1);
    let spec = ProblemSpec {
        world: WorldSpec {
            width: args.size,
            height: args.size,
            resolution_m: 8.0 / args.size as f64,
            complete_concepts: false,
            drop_probability: 0.0,
        },
        ..ProblemSpec::default()
    };
    let solver = ValueIteration::default();
    let bar = ProgressBar::new((args.problems * args.demos.len() * Learner::ALL.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut table = vec![vec![Mean::default(); args.demos.len()]; Learner::ALL.len()];
    for p in 0..args.problems {
        let seed = args.seed + p as u64;
        let problem = IrlProblem::generate(&spec, seed)?;
        let policy = problem.expert_policy(&solver)?;
        let all = demos::demonstrate(
            &problem.mdp,
            &policy,
            &DemoSpec {
                count: most,
                length: args.length,
                epsilon: args.noise,
            },
            seed,
        );
        for (c, &count) in args.demos.iter().enumerate() {
            for (m, method) in Learner::ALL.iter().enumerate() {
                bar.set_message(format!("problem {} · {method} · {count} demos", p + 1));
                let (learned, seconds) = method.learn_timed(
                    &LearnerSettings::default(),
                    &problem.mdp,
                    &problem.basis,
                    &all[..count],
                )?;
                let score = irl::evaluate(
                    &problem.mdp,
                    &problem.basis,
                    &problem.true_weights,
                    &learned.weights,
                    &solver,
                )?;
                let cell = &mut table[m][c];
                cell.evd += score.evd;
                cell.agreement += score.agreement;
                cell.cosine += score.cosine;
                cell.seconds += seconds;
                cell.solves += learned.mdp_solves as f64;
                cell.n += 1;
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    let mut csv = String::from("method,demos,problems,evd,agreement,cosine,learn_seconds,mdp_solves\n");
    println!(
        "IRL on {}x{} maps, {} problem(s), demonstrations of {} steps, noise {}",
        args.size, args.size, args.problems, args.length, args.noise
    );
    println!(
        "{:<11} {:>6} {:>10} {:>10} {:>8} {:>12} {:>7}",
        "method", "demos", "EVD", "agreement", "cosine", "wall ms", "solves"
    );
    for (m, method) in Learner::ALL.iter().enumerate() {
        for (c, &count) in args.demos.iter().enumerate() {
            let cell = &table[m][c];
            let n = cell.n.max(1) as f64;
            let (evd, agreement, cosine, seconds, solves) = (
                cell.evd / n,
                cell.agreement / n,
                cell.cosine / n,
                cell.seconds / n,
                cell.solves / n,
            );
            println!(
                "{method:<11} {count:>6} {evd:>10.4} {agreement:>10.3} {cosine:>8.3} {:>12.3} {solves:>7.1}",
                seconds * 1e3
            );
            let _ = writeln!(
                csv,
                "{method},{count},{},{evd},{agreement},{cosine},{seconds},{solves}",
                cell.n
            );
        }
    }
    files::write_atomic(&args.csv, csv.as_bytes())?;
    eprintln!("wrote {}", args.csv.display());
    Ok(())
}

/// `sarex eval explore`: the object-search table (sarex-eval does the work).
pub fn explore(args: &EvalExploreArgs) -> anyhow::Result<()> {
    let options = sarex_eval::explore::Options {
        pipeline: &args.pipeline,
        policies: args.policies.clone(),
        episodes: args.episodes,
        first_seed: args.first_seed,
        max_steps: args.max_steps,
    };
    let total = (args.episodes * args.policies.len()) as u64;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} episodes, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let report = sarex_eval::explore::run(&options, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if let Some(path) = &args.csv {
        files::write_atomic(path, sarex_eval::explore::csv(&report.rows).as_bytes())?;
    }
    if let Some(path) = &args.plot {
        sarex_eval::plot::results(&report.rows, path)?;
    }
    if let Some(path) = &args.episodes_out {
        let mut text = String::new();
        for (policy, episodes) in &report.episodes {
            for e in episodes {
                let mut v = serde_json::to_value(e)?;
                v["policy"] = policy.clone().into();
                writeln!(text, "{v}")?;
            }
        }
        files::write_atomic(path, text.as_bytes())?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.rows)?);
    } else {
        print!("{}", sarex_eval::explore::table(&report.rows));
        eprintln!(
            "{} episodes x {} policies, seeds {}..={}, {} steps at most, in {:.1} s",
            args.episodes,
            args.policies.len(),
            args.first_seed,
            args.first_seed + args.episodes as u64 - 1,
            args.max_steps,
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// `sarex eval semantics`: the two affordance fits on held-out scenes (sarex-eval does the
/// work).
pub fn semantics(args: &crate::cli::EvalSemanticsArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let rows = sarex_eval::semantics::evaluate(
        args.train,
        args.train_seed,
        args.test,
        args.test_seed,
        args.seen,
        args.targets,
        args.tau,
    )
    .map_err(anyhow::Error::msg)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", sarex_eval::semantics::table(&rows));
        eprintln!(
            "trained on {} scenes (seed {}), tested on {} (seed {}, {} skipped), seen share {}, \
             {} targets, tau {}, in {:.1} s",
            args.train,
            args.train_seed,
            args.test,
            args.test_seed,
            rows.first().map_or(0, |r| r.skipped),
            args.seen,
            args.targets,
            args.tau,
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// `sarex eval episode`: one episode of a policy, traced and drawn (sarex-eval does the
/// work); prints its targets and outcome.
pub fn episode(args: &crate::cli::EvalEpisodeArgs) -> anyhow::Result<()> {
    let over = sarex_eval::explore::overrides(&args.policy).ok_or_else(|| {
        let known: Vec<&str> = sarex_eval::explore::POLICIES.iter().map(|p| p.0).collect();
        anyhow::anyhow!("unknown policy `{}` (one of {})", args.policy, known.join(", "))
    })?;
    let setup = sarex_eval::episode::Setup::from_pipeline(&args.pipeline, &over)?;
    let (episode, trace) = sarex_eval::episode::run(&setup, args.seed, args.max_steps, true)?;
    let trace = trace.ok_or_else(|| anyhow::anyhow!("the episode returned no trace"))?;
    sarex_eval::plot::episode(&trace, &episode, &args.plot)?;
    println!(
        "{} seed {}: {} steps, ended: {}, {}; path {:.2} m (shortest {:.2} m)",
        args.policy,
        episode.seed,
        episode.steps,
        episode.ended,
        if episode.success { "success" } else { "failure" },
        episode.taken_m,
        episode.shortest_m
    );
    for t in &episode.targets {
        let frame = t.frame.map_or_else(|| "-".to_owned(), |f| f.to_string());
        println!(
            "  {:<14} {:<8} {:<13} frame {frame}",
            t.class,
            if t.in_world { "present" } else { "absent" },
            format!("{:?}", t.outcome)
        );
    }
    if episode.targets.is_empty() {
        println!("  no targets chosen");
    }
    eprintln!("wrote {}", args.plot.display());
    Ok(())
}
