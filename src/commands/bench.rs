//! `sarex bench`: the figures that go into BENCHMARKS.md, each measured against a baseline in
//! the same process, since this machine's absolute speed drifts.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_core::generate::demos::{self, DemoSpec, IrlProblem, ProblemSpec};
use sarex_core::mdp::{Action, GridMdp, Order, Stopping, Threads, ValueIteration};

use crate::cli::{BenchArgs, BenchTarget, LearnSemanticsArgs};

pub mod decide;
#[cfg(feature = "foxglove")]
pub mod foxglove;
pub mod hop;
pub mod pipeline;
pub mod record;
pub mod soak;
#[cfg(feature = "zenoh")]
pub mod two_hosts;

/// Runs the chosen benchmarks and prints markdown tables.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.repeats > 0, "--repeats must be at least 1");
    println!("machine: {}", machine());
    if cfg!(debug_assertions) {
        println!("warning: a debug build; run `cargo run --release -- bench` for figures worth keeping");
    }
    if args.target == BenchTarget::Record {
        return record::run(args);
    }
    if args.target == BenchTarget::Soak {
        return soak::run(args);
    }
    if args.target == BenchTarget::Decide {
        return decide::run(&args.map, args.steps, args.quick);
    }
    let all = args.target == BenchTarget::All;
    if all || args.target == BenchTarget::Vi {
        value_iteration(args.repeats)?;
    }
    if all || args.target == BenchTarget::Semantics {
        semantics(args.repeats)?;
    }
    if all || args.target == BenchTarget::Irl {
        irl(args.repeats)?;
    }
    if all || args.target == BenchTarget::Pipeline {
        let sets = (args.set.iter())
            .map(|s| sarex_pipeline::ParamOverride::parse(s).map_err(anyhow::Error::msg))
            .collect::<anyhow::Result<Vec<_>>>()?;
        pipeline::run(args.quick, args.json, &args.map, &sets, args.zenoh, args.foxglove)?;
    }
    if all || args.target == BenchTarget::Hop {
        hop::run(args)?;
    }
    Ok(())
}

/// CPU model and core count, for the record.
fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".to_owned());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} cores available")
}

/// The middle value (the upper of the two middle ones for an even count; NaN for none).
pub(crate) fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied().unwrap_or(f64::NAN)
}

/// A grid of `side`² cells with 10 % random obstacles and a random reward.
fn random_grid(side: usize, seed: u64) -> anyhow::Result<(GridMdp, Vec<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let blocked: Vec<bool> = (0..side * side).map(|_| rng.random_bool(0.1)).collect();
    let reward: Vec<f64> = (0..side * side).map(|_| rng.random_range(-0.01..1.0)).collect();
    Ok((GridMdp::new(side, side, blocked, 0.95, 0.1)?, reward))
}

/// Baseline: value iteration over explicit sparse transition rows, one CSR matrix per action —
/// what pymdptoolbox's sparse ValueIteration does — so the stencil's gain is measured here.
struct SparseBaseline {
    row_start: Vec<usize>,
    column: Vec<usize>,
    probability: Vec<f64>,
}

impl SparseBaseline {
    fn build(mdp: &GridMdp) -> [SparseBaseline; 4] {
        std::array::from_fn(|a| {
            let mut m = SparseBaseline {
                row_start: vec![0],
                column: Vec::new(),
                probability: Vec::new(),
            };
            for s in 0..mdp.num_cells() {
                if !mdp.is_blocked(s) {
                    for (next, p) in mdp.transitions(s, Action::ALL[a]) {
                        m.column.push(next);
                        m.probability.push(p);
                    }
                }
                m.row_start.push(m.column.len());
            }
            m
        })
    }

    /// Sweeps until the same stopping rule as the stencil solver, or `max_sweeps`; returns
    /// (sweeps, backups).
    fn solve(
        matrices: &[SparseBaseline; 4],
        mdp: &GridMdp,
        reward: &[f64],
        epsilon: f64,
        max_sweeps: usize,
    ) -> (usize, u64) {
        let gamma = mdp.gamma();
        let threshold = epsilon * (1.0 - gamma) / (2.0 * gamma);
        let n = mdp.num_cells();
        let (mut v, mut next) = (vec![0.0; n], vec![0.0; n]);
        let free = (0..n).filter(|&s| !mdp.is_blocked(s)).count() as u64;
        let mut sweeps = 0;
        loop {
            sweeps += 1;
            let mut delta: f64 = 0.0;
            for s in 0..n {
                if mdp.is_blocked(s) {
                    continue;
                }
                let mut best = f64::NEG_INFINITY;
                for m in matrices {
                    let range = m.row_start[s]..m.row_start[s + 1];
                    let expected: f64 = m.column[range.clone()]
                        .iter()
                        .zip(&m.probability[range])
                        .map(|(&c, &p)| p * v[c])
                        .sum();
                    best = best.max(reward[s] + gamma * expected);
                }
                delta = delta.max((best - v[s]).abs());
                next[s] = best;
            }
            std::mem::swap(&mut v, &mut next);
            if delta < threshold || sweeps >= max_sweeps {
                return (sweeps, sweeps as u64 * free * 4);
            }
        }
    }
}

fn value_iteration(repeats: usize) -> anyhow::Result<()> {
    println!("\n## Value iteration: state-action backups per second (median of {repeats})\n");
    println!(
        "| grid | states | sweeps | sparse CSR baseline, 1 thread | stencil, 1 thread | stencil, 2 threads | stencil/CSR | 2 threads/1 |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let epsilon = 1e-3;
    let single = super::thread_pool(Some(1))?;
    let double = super::thread_pool(Some(2))?;
    for side in [64usize, 128, 256, 512, 1024] {
        let (mdp, reward) = random_grid(side, side as u64)?;
        // 1024² runs a fixed 40 sweeps (a fifth of convergence), stencil and baseline alike,
        // so that the baseline fits the run time there too; a sweep costs the same either way.
        let max_sweeps = if side >= 1024 { 40 } else { 100_000 };
        let measure = |threads: Threads, pool: &rayon::ThreadPool| -> anyhow::Result<(f64, usize)> {
            let solver = ValueIteration {
                epsilon,
                max_iterations: max_sweeps,
                threads,
                // (pymdptoolbox's rule, as the baseline)
                stopping: Stopping::Sup,
                order: Order::Jacobi,
            };
            let mut rates = Vec::new();
            let mut sweeps = 0;
            for _ in 0..repeats {
                let started = Instant::now();
                let solution = pool.install(|| solver.solve(&mdp, &reward, None))?;
                rates.push(solution.backups as f64 / started.elapsed().as_secs_f64());
                sweeps = solution.iterations;
            }
            Ok((median(rates), sweeps))
        };
        let (one, sweeps) = measure(Threads::Single, &single)?;
        let (two, _) = measure(Threads::Rayon, &double)?;
        let baseline = {
            let matrices = SparseBaseline::build(&mdp);
            let mut rates = Vec::new();
            for _ in 0..repeats.min(3) {
                let started = Instant::now();
                let (_, backups) = SparseBaseline::solve(&matrices, &mdp, &reward, epsilon, max_sweeps);
                rates.push(backups as f64 / started.elapsed().as_secs_f64());
            }
            median(rates)
        };
        let g = |r: f64| format!("{:.3} G/s", r / 1e9);
        println!(
            "| {side}² | {} | {sweeps} | {} | {} | {} | {:.1}× | {:.2}× |",
            side * side,
            g(baseline),
            g(one),
            g(two),
            one / baseline,
            two / one
        );
    }
    Ok(())
}

fn semantics(repeats: usize) -> anyhow::Result<()> {
    println!("\n## `sarex learn semantics`: 10,000 scenes of 50 classes (median of {repeats})\n");
    println!(
        "| scenes | objects per scene | file | whole command (read, learn, write) | of which reading and parsing |"
    );
    println!("|---|---|---|---|---|");
    let dir = std::env::temp_dir().join(format!("sarex-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    // A typical and a dense synthetic vocabulary: (concepts, most concepts per scene).
    let result = [(8usize, 3usize), (24, 10)]
        .iter()
        .try_for_each(|&(concepts, max_concepts)| {
            let scenes = dir.join(format!("scenes-{concepts}.jsonl"));
            super::generate::scenes(&crate::cli::GenScenesArgs {
                count: 10_000,
                seed: 1,
                out: scenes.clone(),
                classes: Some(50),
                concepts,
                max_concepts,
            })?;
            let bytes = std::fs::metadata(&scenes)?.len();
            let args = LearnSemanticsArgs {
                scenes: scenes.clone(),
                out: dir.join("model.json"),
                objects: None,
                concepts: None,
                fit: sarex_core::affordance::Fit::LeastSquares,
            };
            let mut times = Vec::new();
            for _ in 0..repeats {
                let started = Instant::now();
                super::learn::semantics(&args)?;
                times.push(started.elapsed().as_secs_f64());
            }
            // The same file read and parsed alone: the share of the run that is JSON.
            let mut parse = Vec::new();
            let mut objects = 0;
            for _ in 0..repeats {
                let started = Instant::now();
                let records: Vec<(usize, sarex_core::semantics::LabelledScene)> =
                    crate::files::read_jsonl(&scenes)?;
                parse.push(started.elapsed().as_secs_f64());
                objects = records.iter().map(|(_, s)| s.objects.len()).sum::<usize>();
            }
            println!(
                "| 10,000 | {:.1} | {:.1} MB | {:.3} s | {:.3} s |",
                objects as f64 / 10_000.0,
                bytes as f64 / 1e6,
                median(times),
                median(parse)
            );
            anyhow::Ok(())
        });
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn irl(repeats: usize) -> anyhow::Result<()> {
    println!("\n## Reward learning time on the same demonstrations (median of {repeats})\n");
    println!(
        "| map | demos | LfD-IRL | projection | max-ent | projection/LfD | max-ent/LfD | MDP solves (LfD / proj / max-ent) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (side, count) in [(32usize, 32usize), (64, 32)] {
        let spec = ProblemSpec {
            world: sarex_core::generate::world::WorldSpec {
                width: side,
                height: side,
                resolution_m: 8.0 / side as f64,
                complete_concepts: false,
                drop_probability: 0.0,
            },
            ..ProblemSpec::default()
        };
        let problem = IrlProblem::generate(&spec, 7)?;
        let policy = problem.expert_policy(&ValueIteration::default())?;
        let demos = demos::demonstrate(
            &problem.mdp,
            &policy,
            &DemoSpec {
                count,
                length: 40,
                epsilon: 0.1,
            },
            7,
        );
        let mut times = [vec![], vec![], vec![]];
        let mut solves = [0; 3];
        for _ in 0..repeats {
            for (k, method) in sarex_core::irl::Learner::ALL.iter().enumerate() {
                let (learned, seconds) = method.learn_timed(
                    &sarex_core::irl::LearnerSettings::default(),
                    &problem.mdp,
                    &problem.basis,
                    &demos,
                )?;
                times[k].push(seconds);
                solves[k] = learned.mdp_solves;
            }
        }
        let [lfd, projection, maxent] = times.map(median);
        println!(
            "| {side}² | {count} | {:.3} ms | {:.1} ms | {:.1} ms | {:.0}× | {:.0}× | {} / {} / {} |",
            lfd * 1e3,
            projection * 1e3,
            maxent * 1e3,
            projection / lfd,
            maxent / lfd,
            solves[0],
            solves[1],
            solves[2]
        );
    }
    Ok(())
}
