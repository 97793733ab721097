//! Calibrates the detection model (`core::search::detector`): a random walk in 60 generated
//! households (seeds 2000–2059, not used for reporting), 200 frames each. Of the objects in a
//! cell a look counted (the value map stage's own look: free cells, and a table's top up to
//! `surface_m` past its edge), how often the adapter reported the class, per class, by range
//! bin and by floor or surface. Each class's rate is shrunk towards the rate of all classes in
//! the same bin (adding [`PRIOR_WEIGHT`] pseudo-looks at that rate), so a class seen rarely in
//! a bin gets the pooled rate.
//!
//!     cargo run --release -p sarex-eval --example calibrate -- [OUT.json [PIPELINE.toml]]
//!
//! prints the pooled table and, with OUT.json, writes the model (`pipelines/models/detector.json`
//! is made so, by `pipelines/models/regenerate.sh`). The sensor's, the adapter's and the look's
//! parameters come from PIPELINE.toml (default `pipelines/default.toml`).

use std::collections::BTreeMap;

use sarex_core::mdp::Action;
use sarex_core::search::detector::{DetectorModel, RangeTable};
use sarex_core::search::visibility::{self, GridGeometry, ViewModel};
use sarex_ipc_types::{DepthFrame, SegmentationFrame, boxed_default};
use sarex_sensor_bridge::bridge::Simulation;

/// Upper edges (m) of the range bins.
const EDGES_M: [f64; 5] = [0.5, 1.0, 1.5, 2.0, 2.5];
/// Pseudo-looks at the pooled rate added to each class's count.
const PRIOR_WEIGHT: f64 = 8.0;
const SEEDS: std::ops::Range<u64> = 2000..2060;
const FRAMES: usize = 200;

/// (looks, detections) per surface (0 floor, 1 surface) and range bin.
type Counts = [[(u64, u64); EDGES_M.len()]; 2];

fn main() {
    let out = std::env::args().nth(1);
    let pipeline = std::env::args()
        .nth(2)
        .unwrap_or_else(|| "pipelines/default.toml".to_owned());
    let setup = sarex_eval::episode::Setup::from_pipeline(std::path::Path::new(&pipeline), &[])
        .unwrap_or_else(|e| panic!("{pipeline}: {e}"));
    let view = ViewModel {
        near_m: 0.0,
        far_m: EDGES_M[EDGES_M.len() - 1],
        surface_m: setup.valuemap.view_surface_m,
        ..ViewModel::default()
    };
    let names = sarex_core::generate::vocabulary::Vocabulary::household().class_names();
    let mut per_class: BTreeMap<String, Counts> = BTreeMap::new();
    let mut pooled: Counts = Default::default();
    for seed in SEEDS {
        let mut sim = Simulation::new(&setup.sensor, seed).expect("simulation");
        let world = sim.world().clone();
        let free: Vec<bool> = world.occupancy().iter().map(|&o| !o).collect();
        let grid = GridGeometry {
            width: world.width(),
            height: world.height(),
            resolution_m: world.resolution_m(),
            origin_m: [0.0, 0.0],
        };
        let mut depth = boxed_default::<DepthFrame>();
        let mut segmentation = boxed_default::<SegmentationFrame>();
        let mut state = 12345u64 ^ seed; // xorshift: the walk's own stream
        for _ in 0..FRAMES {
            sim.render(&mut depth, &mut segmentation).expect("render");
            let detections =
                sarex_seg_adapter::detect(&setup.adapter, &depth, &segmentation).expect("detect");
            let camera = sarex_valuemap_stage::camera_view(&depth);
            let rays = visibility::column_rays(
                &camera,
                &depth.depth_mm,
                setup.valuemap.view_stride as usize,
                view.floor_m,
            );
            let seen = visibility::seen_cells(&grid, &free, [camera.x_m, camera.y_m], &rays, &view);
            for o in world.objects() {
                let Some(cell) = grid.cell_at([o.position[0], o.position[1]]) else {
                    continue;
                };
                let Some(&(_, t)) = seen.iter().find(|(s, _)| *s == cell) else {
                    continue;
                };
                let Some(bin) = EDGES_M.iter().position(|&e| t <= e) else {
                    continue;
                };
                let detected = detections.iter().any(|d| d.class_id == o.class);
                let surface = usize::from(!free[cell]);
                for counts in [
                    per_class.entry(names[usize::from(o.class)].clone()).or_default(),
                    &mut pooled,
                ] {
                    counts[surface][bin].0 += 1;
                    counts[surface][bin].1 += u64::from(detected);
                }
            }
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            sim.apply(Action::ALL[(state % 4) as usize]);
        }
    }
    let rate = |(n, k): (u64, u64)| k as f64 / n.max(1) as f64;
    println!("pooled p_d (detections/looks) by range bin, floor | surface:");
    for (b, edge) in EDGES_M.iter().enumerate() {
        println!(
            "  ≤ {edge:.1} m: {:>5}/{:<5} = {:.2} | {:>5}/{:<5} = {:.2}",
            pooled[0][b].1,
            pooled[0][b].0,
            rate(pooled[0][b]),
            pooled[1][b].1,
            pooled[1][b].0,
            rate(pooled[1][b])
        );
    }
    let pooled_rate: [[f64; EDGES_M.len()]; 2] =
        std::array::from_fn(|s| std::array::from_fn(|b| rate(pooled[s][b])));
    let shrunk = |counts: &Counts, s: usize| -> Vec<f64> {
        (0..EDGES_M.len())
            .map(|b| {
                let (n, k) = counts[s][b];
                let p = (k as f64 + PRIOR_WEIGHT * pooled_rate[s][b]) / (n as f64 + PRIOR_WEIGHT);
                (p * 1000.0).round() / 1000.0
            })
            .collect()
    };
    println!("per class, floor | surface (shrunk towards the pooled rate):");
    let mut classes = BTreeMap::new();
    for (name, counts) in &per_class {
        let table = RangeTable {
            floor: shrunk(counts, 0),
            surface: shrunk(counts, 1),
        };
        let looks: u64 = counts.iter().flatten().map(|c| c.0).sum();
        println!(
            "  {name:<14} {:?} | {:?} ({looks} looks)",
            table.floor, table.surface
        );
        classes.insert(name.clone(), table);
    }
    let model = DetectorModel {
        edges_m: EDGES_M.to_vec(),
        default: RangeTable {
            floor: pooled_rate[0]
                .iter()
                .map(|p| (p * 1000.0).round() / 1000.0)
                .collect(),
            surface: pooled_rate[1]
                .iter()
                .map(|p| (p * 1000.0).round() / 1000.0)
                .collect(),
        },
        classes,
        source: format!(
            "eval/examples/calibrate.rs: random walk, seeds {}..{}, {FRAMES} frames each; adapter min_pixels {}, stride {}; \
             per class shrunk towards the pooled rate with {PRIOR_WEIGHT} pseudo-looks",
            SEEDS.start, SEEDS.end, setup.adapter.min_pixels, setup.adapter.stride
        ),
    };
    model.validate().expect("a valid model");
    if let Some(path) = out {
        let text = serde_json::to_string_pretty(&model).expect("json");
        std::fs::write(&path, text + "\n").expect("write the model");
        println!("wrote {path}");
    }
}
