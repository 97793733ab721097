//! Value-iteration throughput: state-action backups per second on 64², 256² and 1024² grids,
//! on one thread and on the whole rayon pool.
//!
//! ```text
//! cargo run --release -p sarex-core --example vi_throughput            # 64 256 1024
//! cargo run --release -p sarex-core --example vi_throughput -- 128 181 # other sides
//! ```
//!
//! Each grid has 10 % random obstacles, a random reward, gamma = 0.99, slip = 0.1; every solve
//! runs up to about 5·10⁸ backups (epsilon is tiny, so only an exact floating-point fixed point
//! stops it early). Solves are repeated for at least a second and the fastest is reported,
//! timing the whole `solve` call (allocation and policy extraction included). A backup is one Q(s, a) inside a sweep: 4 per free cell
//! per sweep ([`Solution::backups`](sarex_core::mdp::Solution::backups)).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_core::mdp::{GridMdp, Threads, ValueIteration};
use std::time::Instant;

fn main() {
    let pool_threads = rayon::current_num_threads();
    println!(
        "{:>10} {:>8} {:>8} {:>14} {:>14}",
        "grid", "threads", "sweeps", "ms/solve", "Gbackups/s"
    );
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("grid sides are positive integers"))
        .collect();
    let sides = if args.is_empty() {
        vec![64, 256, 1024]
    } else {
        args
    };
    for side in sides {
        let mut rng = ChaCha8Rng::seed_from_u64(side as u64);
        let cells = side * side;
        let blocked: Vec<bool> = (0..cells).map(|_| rng.random_bool(0.1)).collect();
        let reward: Vec<f64> = (0..cells).map(|_| rng.random_range(-0.01..1.0)).collect();
        let mdp = GridMdp::new(side, side, blocked, 0.99, 0.1).unwrap();
        // About 5·10⁸ backups per solve, at least 20 sweeps.
        let sweeps = (5e8 / (4.0 * mdp.num_free() as f64)).clamp(20.0, 100_000.0) as usize;
        for (label, threads) in [("1", Threads::Single), ("pool", Threads::Rayon)] {
            let vi = ValueIteration {
                epsilon: 1e-300,
                max_iterations: sweeps,
                threads,
            };
            // Repeat for at least a second (and three solves); keep the fastest solve, the
            // one least disturbed by other work on the machine.
            let mut best = f64::INFINITY;
            let mut backups = 0;
            let mut iterations = 0;
            let mut solves = 0;
            let clock = Instant::now();
            while solves < 3 || clock.elapsed().as_secs_f64() < 1.0 {
                let start = Instant::now();
                let sol = vi.solve(&mdp, &reward, None).unwrap();
                best = best.min(start.elapsed().as_secs_f64());
                backups = sol.backups;
                iterations = sol.iterations;
                solves += 1;
            }
            let shown = if label == "1" {
                "1".to_string()
            } else {
                pool_threads.to_string()
            };
            println!(
                "{:>10} {:>8} {:>8} {:>14.2} {:>14.3}",
                format!("{side}²"),
                shown,
                iterations,
                best * 1e3,
                backups as f64 / best / 1e9
            );
        }
    }
}
