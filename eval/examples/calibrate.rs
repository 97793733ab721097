//! Calibrates the look's detection probability p_d (`ViewModel::default`): a random walk in
//! 30 generated households (seeds 2000–2029, not used for reporting), 150 frames each; of the
//! objects standing in a cell the look counted (near range 0, far range 6 m), how many the
//! adapter reported, by range. Also the same for the viewpoint model (`visibility::viewpoints`,
//! the robot's cell and heading among the object's viewpoints).
//!
//!     cargo run --release -p sarex-eval --example calibrate

use sarex_core::mdp::Action;
use sarex_core::search::visibility::{self, GridGeometry, ViewModel};
use sarex_ipc_types::{DepthFrame, SegmentationFrame, boxed_default};
use sarex_sensor_bridge::bridge::Simulation;

const BIN_M: f64 = 0.5;
const BINS: usize = 12;

fn main() {
    let setup =
        sarex_eval::episode::Setup::from_pipeline(std::path::Path::new("pipelines/default.toml"), &[])
            .expect("pipelines/default.toml");
    let small_only = std::env::var("SMALL").is_ok(); // only objects of at most 8 cm
    let mut seen_bins = [(0usize, 0usize); BINS];
    let mut viewpoint_bins = [(0usize, 0usize); BINS];
    let view = ViewModel {
        near_m: 0.0,
        far_m: 6.0,
        ..ViewModel::default()
    };
    let count = |bins: &mut [(usize, usize); BINS], range_m: f64, detected: bool| {
        if let Some(bin) = bins.get_mut((range_m / BIN_M) as usize) {
            bin.0 += 1;
            bin.1 += usize::from(detected);
        }
    };
    for seed in 2000..2030u64 {
        let mut sim = Simulation::new(&setup.sensor, seed).expect("simulation");
        let world = sim.world().clone();
        let free: Vec<bool> = world.occupancy().iter().map(|&o| !o).collect();
        let opaque: Vec<bool> = free.iter().map(|f| !f).collect();
        let grid = GridGeometry {
            width: world.width(),
            height: world.height(),
            resolution_m: world.resolution_m(),
            origin_m: [0.0, 0.0],
        };
        let mut depth = boxed_default::<DepthFrame>();
        let mut segmentation = boxed_default::<SegmentationFrame>();
        let mut state = 12345u64 ^ seed; // xorshift: the walk's own stream
        for _ in 0..150 {
            sim.render(&mut depth, &mut segmentation).expect("render");
            let detections =
                sarex_seg_adapter::detect(&setup.adapter, &depth, &segmentation).expect("detect");
            let camera = sarex_valuemap_stage::camera_view(&depth);
            let rays = visibility::column_rays(&camera, &depth.depth_mm, 2, view.floor_m);
            let seen = visibility::seen_cells(&grid, &free, [camera.x_m, camera.y_m], &rays, &view);
            let pose = sim.robot_pose();
            let heading = Action::ALL
                .iter()
                .position(|&a| (visibility::heading_yaw(a) - pose.yaw_rad).cos() > 0.99)
                .unwrap_or(0) as u8;
            for o in world.objects() {
                if small_only && o.size_m > 0.085 {
                    continue;
                }
                let p = [o.position[0], o.position[1]];
                let detected = detections.iter().any(|d| d.class_id == o.class);
                if let Some(&(_, t)) = grid
                    .cell_at(p)
                    .and_then(|cell| seen.iter().find(|(s, _)| *s == cell))
                {
                    count(&mut seen_bins, t, detected);
                }
                let viewpoints = visibility::viewpoints(&grid, &free, &opaque, p, &view, 35f64.to_radians());
                if viewpoints.contains(&(pose.cell as usize, heading)) {
                    let c = grid.centre(pose.cell as usize);
                    count(&mut viewpoint_bins, (c[0] - p[0]).hypot(c[1] - p[1]), detected);
                }
            }
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            sim.apply(Action::ALL[(state % 4) as usize]);
        }
    }
    let share = |(n, k): (usize, usize)| k as f64 / n.max(1) as f64;
    for (i, (s, v)) in seen_bins.iter().zip(&viewpoint_bins).enumerate() {
        println!(
            "{:.1}-{:.1} m: seen cell {}/{} = {:.2}   viewpoint {}/{} = {:.2}",
            i as f64 * BIN_M,
            (i + 1) as f64 * BIN_M,
            s.1,
            s.0,
            share(*s),
            v.1,
            v.0,
            share(*v)
        );
    }
}
