//! `sarex bench decide`: value iteration per decision, the policy stage's solve as it runs in
//! an episode. One episode of `pipelines/realtime.toml` (lockstep, in process, through the
//! stage structs) gives the sequence of decision problems — each frame's reward R = ωᵀφ, the
//! map and the robot's cell — and each solver variant then solves that same sequence, each
//! warm-started from its own previous solution, as the stage does. The baseline is Jacobi
//! sweeps with the sup-norm test (the solver before issue 15, pymdptoolbox's rule). A solve is
//! timed as the stage's decision: the values, then the action at the robot's cell (the grid's
//! greedy policy, derived after the action, is not counted). The budgeted variants are the
//! policy's `budget_ms`: a solve cut at the budget is counted and acted on, then solved on to
//! the stopping test untimed (as the stage does after the action while no new basis waits:
//! at 30 Hz there is time), and the next one starts from there; the problems stay those of the
//! unbudgeted episode, so the actions column says how often a cut decision chose otherwise
//! than a converged one. Every variant sweeps on one thread but one, the default on two
//! (a pool of its own, as the stage's `solve_threads`).

use std::path::Path;
use std::time::{Duration, Instant};

use sarex_core::mdp::{Action, GridMdp, Order, Stopping, Threads, ValueIteration, greedy_action};
use sarex_eval::episode::{self, Setup};
use sarex_policy_stage::{Policy, decision_start, first_start, value_targets};

/// Steps with `--quick` (the machinery only).
const QUICK_STEPS: u64 = 12;

/// One decision problem of the episode.
struct Problem {
    mdp: GridMdp,
    reward: Vec<f64>,
    cell: usize,
    /// The basis's search targets ([`value_targets`]).
    targets: Vec<u16>,
}

/// A solver variant: its name and settings.
struct Variant {
    name: &'static str,
    stopping: Stopping,
    order: Order,
    /// Where a solve starts.
    start: Start,
    /// The decision's time budget in ms (the policy's `budget_ms`), if any.
    budget_ms: Option<f64>,
    /// Threads sweeping (the policy's `solve_threads`; more than one on a pool of their own).
    threads: usize,
    /// The sweeps' AVX2 copies allowed where the CPU has them ([`sarex_core::simd::wide`]).
    wide: bool,
}

const VARIANTS: [Variant; 10] = [
    Variant {
        name: "Jacobi, sup-norm test (baseline)",
        stopping: Stopping::Sup,
        order: Order::Jacobi,
        start: Start::Last,
        budget_ms: None,
        threads: 1,
        wide: true,
    },
    Variant {
        name: "Jacobi, span test",
        stopping: Stopping::Span,
        order: Order::Jacobi,
        start: Start::Last,
        budget_ms: None,
        threads: 1,
        wide: true,
    },
    Variant {
        name: "changed cells, sup-norm test",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::Last,
        budget_ms: None,
        threads: 1,
        wide: true,
    },
    Variant {
        name: "changed cells, span test",
        stopping: Stopping::Span,
        order: Order::Changed,
        start: Start::Last,
        budget_ms: None,
        threads: 1,
        wide: true,
    },
    Variant {
        name: "changed cells, sup-norm test, coarse first start (the stage's default until 2026-12-24)",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::CoarseFirst,
        budget_ms: None,
        threads: 1,
        wide: true,
    },
    Variant {
        name: "changed cells, sup-norm test, coarse start at the first and at new targets (the stage's default)",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::Stage,
        budget_ms: None,
        threads: 1,
        wide: true,
    },
    Variant {
        name: "the default with a 4 ms budget",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::Stage,
        budget_ms: Some(4.0),
        threads: 1,
        wide: true,
    },
    Variant {
        name: "the default with a 2 ms budget",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::Stage,
        budget_ms: Some(2.0),
        threads: 1,
        wide: true,
    },
    Variant {
        name: "the default on two threads",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::Stage,
        budget_ms: None,
        threads: 2,
        wide: true,
    },
    Variant {
        name: "the default in x86-64's baseline instructions (SSE2, no AVX2 copies)",
        stopping: Stopping::Sup,
        order: Order::Changed,
        start: Start::Stage,
        budget_ms: None,
        threads: 1,
        wide: false,
    },
];

/// Where a variant's solve starts.
#[derive(Clone, Copy, PartialEq)]
enum Start {
    /// From the last decision's values (from 0 at the first).
    Last,
    /// From the last values, the first from the coarse grid on large maps ([`first_start`]).
    CoarseFirst,
    /// As the stage's ([`decision_start`]): also from the coarse grid when the search targets
    /// change.
    Stage,
}

/// What one variant did over the sequence.
struct Outcome {
    sweeps: Vec<f64>,
    /// Backups over those of a sweep of every cell.
    work: Vec<f64>,
    millis: Vec<f64>,
    actions: Vec<Action>,
    /// Decisions cut at the budget (their solve had not met the test).
    cut: usize,
}

/// `sarex bench decide [--map 128,256] [--steps N] [--quick]`.
pub fn run(maps: &[u32], steps: u64, quick: bool) -> anyhow::Result<()> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/realtime.toml");
    let maps = if maps.is_empty() { &[128][..] } else { maps };
    let sides = super::pipeline::MAP_SIDES;
    if let Some(bad) = maps.iter().find(|m| !sides.contains(m)) {
        anyhow::bail!(
            "--map {bad}: a side must be {} to {} cells",
            sides.start(),
            sides.end()
        );
    }
    let steps = if quick { QUICK_STEPS } else { steps };
    println!(
        "\n## Value iteration per decision: one episode's rewards (`pipelines/realtime.toml`, seed of the file, {steps} steps), each variant warm-started from its own last solution{}\n",
        super::pipeline::quick_note(quick)
    );
    println!(
        "| map | variant | decisions | cut at the budget | sweeps p50 / p99 / max | in whole sweeps p50 / p99 | solve ms p50 / p99 / max | p50, p99 / baseline | action as the baseline's |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for &side in maps {
        let problems = episode_problems(&file, side, steps)?;
        let outcomes: Vec<Outcome> = VARIANTS
            .iter()
            .map(|v| solve_all(v, &problems))
            .collect::<Result<_, _>>()?;
        let base = &outcomes[0];
        for (variant, o) in VARIANTS.iter().zip(&outcomes) {
            let same = o
                .actions
                .iter()
                .zip(&base.actions)
                .filter(|(a, b)| a == b)
                .count();
            println!(
                "| {side}² | {} | {} | {} | {:.0} / {:.0} / {:.0} | {:.1} / {:.1} | {:.3} / {:.3} / {:.3} | {:.2}×, {:.2}× | {same} of {} |",
                variant.name,
                o.millis.len(),
                o.cut,
                percentile(&o.sweeps, 0.5),
                percentile(&o.sweeps, 0.99),
                percentile(&o.sweeps, 1.0),
                percentile(&o.work, 0.5),
                percentile(&o.work, 0.99),
                percentile(&o.millis, 0.5),
                percentile(&o.millis, 0.99),
                percentile(&o.millis, 1.0),
                percentile(&o.millis, 0.5) / percentile(&base.millis, 0.5),
                percentile(&o.millis, 0.99) / percentile(&base.millis, 0.99),
                o.actions.len(),
            );
        }
    }
    Ok(())
}

/// The decision problems of one episode on a `side`² map.
fn episode_problems(file: &Path, side: u32, steps: u64) -> anyhow::Result<Vec<Problem>> {
    let side_value = toml::Value::Integer(i64::from(side));
    let setup = Setup::from_pipeline(
        file,
        &[
            ("sensor-bridge", "world_width", side_value.clone()),
            ("sensor-bridge", "world_height", side_value),
            // (the problems are the unbudgeted episode's; the variants bring their budgets)
            ("policy", "budget_ms", toml::Value::Float(0.0)),
        ],
    )?;
    let policy = Policy::new(&setup.policy, setup.weights.clone(), 0).map_err(anyhow::Error::msg)?;
    let seed = super::pipeline::load(file, &[])?.seed;
    let mut problems = Vec::new();
    let mut failed = None;
    episode::run_observed(&setup, seed, steps, false, &mut |step| {
        let (w, h) = (step.basis.width as usize, step.basis.height as usize);
        let blocked = step.basis.blocked[..w * h].iter().map(|&b| b != 0).collect();
        match GridMdp::new(w, h, blocked, setup.policy.gamma, setup.policy.slip) {
            Ok(mdp) => problems.push(Problem {
                mdp,
                reward: policy.reward(step.basis),
                cell: step.from,
                targets: value_targets(step.basis).to_vec(),
            }),
            Err(e) => failed = Some(e.to_string()),
        }
    })?;
    if let Some(e) = failed {
        anyhow::bail!("a decision's map: {e}");
    }
    Ok(problems)
}

/// Solves the sequence with one variant, warm-starting each solve from the previous one.
fn solve_all(variant: &Variant, problems: &[Problem]) -> anyhow::Result<Outcome> {
    sarex_core::simd::set_wide(variant.wide);
    let outcome = if variant.threads > 1 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(variant.threads)
            .build()
            .map_err(anyhow::Error::from)
            .and_then(|pool| pool.install(|| solve_all_here(variant, problems)))
    } else {
        solve_all_here(variant, problems)
    };
    sarex_core::simd::set_wide(true);
    outcome
}

/// [`solve_all`] on the threads of the current rayon pool when the variant has more than one.
fn solve_all_here(variant: &Variant, problems: &[Problem]) -> anyhow::Result<Outcome> {
    let solver = ValueIteration {
        epsilon: 0.01,
        max_iterations: 100_000,
        threads: if variant.threads > 1 {
            Threads::Rayon
        } else {
            Threads::Single
        },
        stopping: variant.stopping,
        order: variant.order,
    };
    let mut outcome = Outcome {
        sweeps: Vec::new(),
        work: Vec::new(),
        millis: Vec::new(),
        actions: Vec::new(),
        cut: 0,
    };
    let mut last: Option<Vec<f64>> = None;
    let mut last_targets: Option<&[u16]> = None;
    for p in problems {
        let started = Instant::now();
        let deadline = (variant.budget_ms).map(|ms| started + Duration::from_secs_f64(ms / 1e3));
        let start = match (variant.start, last.take()) {
            (Start::Stage, last) => {
                let same_targets = last_targets == Some(&p.targets[..]);
                decision_start(&p.mdp, &p.reward, &solver, last, same_targets)?
            }
            (Start::CoarseFirst, None) => first_start(&p.mdp, &p.reward, &solver)?,
            (_, last) => last,
        };
        last_targets = Some(&p.targets);
        let (solution, _) = solver.solve_values_until(&p.mdp, &p.reward, start, Vec::new(), deadline)?;
        outcome.cut += usize::from(!solution.converged);
        let action = greedy_action(&p.mdp, &p.reward, &solution.values, p.cell)
            .ok_or_else(|| anyhow::anyhow!("the robot's cell {} is blocked", p.cell))?;
        outcome.millis.push(started.elapsed().as_secs_f64() * 1e3);
        outcome.sweeps.push(solution.iterations as f64);
        outcome
            .work
            .push(solution.backups as f64 / (4 * p.mdp.num_free()).max(1) as f64);
        outcome.actions.push(action);
        // (after the action, untimed: the stage's refinement)
        last = Some(if solution.converged {
            solution.values
        } else {
            solver
                .solve_values(&p.mdp, &p.reward, Some(&solution.values))?
                .values
        });
    }
    Ok(outcome)
}

/// The `q`-quantile of `xs` (nearest rank; 1.0 is the maximum).
fn percentile(xs: &[f64], q: f64) -> f64 {
    let mut sorted = xs.to_vec();
    sorted.sort_by(f64::total_cmp);
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}
