//! Where a frame's work goes, stage by stage, without the transports: one lockstep episode of
//! `pipelines/realtime.toml` in one process (the stage structs, as `sarex_eval::episode`
//! runs them), each stage's call timed on every frame.
//!
//! ```text
//! cargo run --release -p sarex-eval --example frame_times -- [SIDE] [STEPS] [RENDER_THREADS] [WIDE]
//! ```
//!
//! SIDE: the square world's side in cells (128); STEPS: the most frames (900);
//! RENDER_THREADS: the sensor's `render_threads` (2); WIDE: 0 to keep the hot loops in the
//! baseline instructions, without their AVX2 copies (`sarex_core::simd`; 1). Prints
//! p50/p90/p99/max per stage and the twelve slowest frames' split (the figures of
//! BENCHMARKS.md, issue 15).

use std::error::Error;
use std::path::Path;
use std::time::Instant;

use sarex_eval::episode::Setup;
use sarex_ipc_types::{
    BasisMaps, DepthFrame, OccupancyMap, STATUS_DONE, STATUS_MOVING, SegmentationFrame, SemanticState,
    boxed_default,
};
use sarex_policy_stage::Policy;
use sarex_semantic_stage::Fusion;
use sarex_sensor_bridge::bridge::{MAP_EVERY, Simulation};
use sarex_valuemap_stage::ValueMapper;

/// The timed calls, in a frame's order.
const PARTS: [&str; 6] = ["render", "detect", "fusion", "look", "basis", "decide"];

fn main() -> Result<(), Box<dyn Error>> {
    let arg = |i: usize, default: u64| -> Result<u64, Box<dyn Error>> {
        Ok(std::env::args()
            .nth(i)
            .map(|s| s.parse())
            .transpose()?
            .unwrap_or(default))
    };
    let (side, steps, threads) = (arg(1, 128)?, arg(2, 900)?, arg(3, 2)?);
    let wide = arg(4, 1)? != 0;
    sarex_core::simd::set_wide(wide);
    let size = toml::Value::Integer(i64::try_from(side)?);
    let setup = Setup::from_pipeline(
        Path::new("pipelines/realtime.toml"),
        &[
            ("sensor-bridge", "world_width", size.clone()),
            ("sensor-bridge", "world_height", size),
        ],
    )?;
    let seed = 2;
    let mut sim = Simulation::new(&setup.sensor, seed)?.with_render_threads(usize::try_from(threads)?)?;
    let mut fusion = Fusion::new(setup.model.clone(), setup.semantic.tau, setup.semantic.targets)?;
    let mut mapper = ValueMapper::new(
        setup.valuemap_model.clone(),
        setup.valuemap.clone(),
        setup.detector.clone(),
    )?;
    let mut policy = Policy::new(&setup.policy, setup.weights.clone(), seed)?;
    let (mut depth, mut segmentation) = (
        boxed_default::<DepthFrame>(),
        boxed_default::<SegmentationFrame>(),
    );
    let (mut map, mut state) = (boxed_default::<OccupancyMap>(), boxed_default::<SemanticState>());
    let mut basis = boxed_default::<BasisMaps>();
    let mut frames: Vec<(u64, [f64; 6], usize)> = Vec::new();
    let ms = |since: Instant| since.elapsed().as_secs_f64() * 1e3;
    for frame in 0..steps {
        let mut t = [0.0; 6];
        let start = Instant::now();
        sim.render(&mut depth, &mut segmentation)?;
        if frame.is_multiple_of(MAP_EVERY) {
            sim.map(&mut map);
        }
        t[0] = ms(start);
        let pose = sim.robot_pose();
        let start = Instant::now();
        let detections = sarex_seg_adapter::detect(&setup.adapter, &depth, &segmentation)?;
        t[1] = ms(start);
        let start = Instant::now();
        fusion.update(frame, &detections);
        fusion.state(&mut state);
        t[2] = ms(start);
        let start = Instant::now();
        mapper.look(&depth, frame, &map)?;
        t[3] = ms(start);
        let start = Instant::now();
        mapper.basis(frame, &state, &map, &mut basis)?;
        t[4] = ms(start);
        let start = Instant::now();
        let (status, decision) = policy.step(&basis, &pose)?;
        t[5] = ms(start);
        policy.refine(std::time::Duration::MAX)?; // (after the action, untimed: the stage's)
        frames.push((frame, t, decision.sweeps));
        if status == STATUS_DONE {
            break;
        }
        if status == STATUS_MOVING {
            sim.apply(decision.action);
        }
    }
    println!(
        "{side}² map, {} frames, render on {threads} threads, AVX2 copies {} (ms)",
        frames.len(),
        if wide { "allowed" } else { "forbidden" }
    );
    for (i, part) in PARTS.iter().enumerate() {
        let mut times: Vec<f64> = frames.iter().map(|(_, t, _)| t[i]).collect();
        times.sort_by(f64::total_cmp);
        let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
        println!(
            "{part:8} p50 {:7.3}  p90 {:7.3}  p99 {:7.3}  max {:7.3}",
            q(0.5),
            q(0.9),
            q(0.99),
            q(1.0)
        );
    }
    frames.sort_by(|a, b| b.1.iter().sum::<f64>().total_cmp(&a.1.iter().sum::<f64>()));
    println!("slowest frames: {PARTS:?}, sweeps");
    for (frame, t, sweeps) in frames.iter().take(12) {
        let split: Vec<String> = t.iter().map(|x| format!("{x:.2}")).collect();
        println!(
            "frame {frame:4}: {:7.2} = {}, {sweeps} sweeps",
            t.iter().sum::<f64>(),
            split.join(" + ")
        );
    }
    Ok(())
}
