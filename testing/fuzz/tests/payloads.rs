//! Samples as a foreign stage binary may write them: every field of a payload set from a
//! random stream (sizes at and past their capacities, NaN and infinite floats, class ids
//! past the model's, `NO_CLASS`), the way a `binary = ...` stage of another build could fill
//! the shared memory. The payloads are plain `#[repr(C)]` data, built here field by field
//! from [`sarex_ipc_types::boxed_default`] (no `unsafe`).
//!
//! - `validate()` never panics, on every payload type a stage receives;
//! - a sample that passes the receiving stage's checks does not make its algorithm panic:
//!   the seg adapter's `detect`, the semantic stage's `Fusion::update`/`state`, the value
//!   map's `ValueMapper::look`/`basis`, the policy's `Policy::step`. (The sensor bridge's
//!   action is one byte read through `Action::from_index`, with a default; its step needs
//!   the simulation loop and is not driven here.)
//!
//! Maps and images are kept small for the algorithm targets (at most 48 cells or pixels a
//! side) so that a case costs milliseconds; `validate` gets every size.

use std::path::Path;
use std::sync::LazyLock;

use proptest::prelude::*;
use sarex_ipc_types::{
    ActionCommand, BasisMaps, DepthFrame, Detections, MAX_BASIS, MAX_CLASSES, MAX_CONCEPTS, MAX_DETECTIONS,
    MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH, MAX_MAP_SIDE, MAX_TARGETS, NO_CLASS, OccupancyMap, RobotPose,
    SegmentationFrame, SemanticState, TargetEstimates, Validate, ValueGrid, WorldTruth, boxed_default,
};

/// A random stream with a bias to the values at the edges of each field's domain.
pub struct Stream(u64);

impl Stream {
    fn next(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// A size or count: 0, 1, the capacity, one past it, the type's maximum, or up to `small`.
    fn size(&mut self, capacity: usize, small: usize) -> u64 {
        let r = self.next();
        match r % 10 {
            0 => 0,
            1 => 1,
            2 => capacity as u64,
            3 => capacity as u64 + 1,
            4 => u64::from(u32::MAX),
            _ => (r >> 8) % (small as u64 + 1),
        }
    }

    fn f32(&mut self) -> f32 {
        let r = self.next();
        match r % 16 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => -0.0,
            4 => f32::MAX,
            5 => f32::MIN_POSITIVE,
            6 => f32::from_bits(1),
            7 => f32::from_bits((r >> 16) as u32),
            8 => 1.0,
            _ => ((r >> 16) % 20_000) as f32 / 1000.0 - 10.0,
        }
    }

    fn unit(&mut self) -> f32 {
        match self.next() % 4 {
            0 => self.f32(),
            _ => (self.next() % 1001) as f32 / 1000.0,
        }
    }

    fn f64(&mut self) -> f64 {
        match self.next() % 3 {
            0 => f64::from(self.f32()),
            _ => (self.next() % 10_000) as f64 / 1000.0,
        }
    }

    fn class(&mut self, classes: usize) -> u16 {
        let r = self.next();
        match r % 8 {
            0 => NO_CLASS,
            1 => classes as u16,
            2 => u16::MAX - 1,
            _ => ((r >> 8) % (classes as u64 + 1)) as u16,
        }
    }

    fn byte(&mut self) -> u8 {
        match self.next() % 4 {
            0 => 0,
            1 => 1,
            2 => 255,
            _ => self.next() as u8,
        }
    }
}

fn pose(s: &mut Stream, cells: usize) -> RobotPose {
    RobotPose {
        x_m: s.f64(),
        y_m: s.f64(),
        yaw_rad: s.f64(),
        camera_height_m: s.f64(),
        cell: s.size(cells, cells) as u32,
        step: s.next() as u32,
    }
}

fn depth(s: &mut Stream, small: usize) -> Box<DepthFrame> {
    let mut d = boxed_default::<DepthFrame>();
    d.intrinsics.width = s.size(MAX_IMAGE_WIDTH, small) as u32;
    d.intrinsics.height = s.size(MAX_IMAGE_HEIGHT, small) as u32;
    let k = &mut d.intrinsics;
    (k.fx, k.fy, k.cx, k.cy) = (s.f32(), s.f32(), s.f32(), s.f32());
    d.pose = pose(s, 64 * 64);
    let used = (d.intrinsics.width as usize * d.intrinsics.height as usize).min(d.depth_mm.len());
    for v in &mut d.depth_mm[..used] {
        *v = match s.next() % 4 {
            0 => 0,
            1 => u16::MAX,
            _ => (s.next() % 8000) as u16,
        };
    }
    d
}

fn segmentation(s: &mut Stream, small: usize) -> Box<SegmentationFrame> {
    let mut f = boxed_default::<SegmentationFrame>();
    f.width = s.size(MAX_IMAGE_WIDTH, small) as u32;
    f.height = s.size(MAX_IMAGE_HEIGHT, small) as u32;
    f.num_classes = s.size(MAX_CLASSES, 40) as u32;
    let used = (f.width as usize * f.height as usize).min(f.class_id.len());
    let classes = f.num_classes as usize;
    for i in 0..used {
        f.class_id[i] = s.class(classes);
        f.confidence[i] = s.byte();
    }
    f
}

/// A map of any cell side (validation refuses those outside 1 cm to 1 m: a finer one, which
/// validated once, made the value map allocate 23 GB).
fn map(s: &mut Stream, small: usize) -> Box<OccupancyMap> {
    let mut m = boxed_default::<OccupancyMap>();
    m.width = s.size(MAX_MAP_SIDE, small) as u32;
    m.height = s.size(MAX_MAP_SIDE, small) as u32;
    m.resolution_m = match s.next() % 3 {
        0 => s.f32(),
        1 => 0.01 + (s.next() % 1000) as f32 / 1000.0,
        _ => 0.125,
    };
    (m.origin_x_m, m.origin_y_m) = (s.f32(), s.f32());
    let used = (m.width as usize * m.height as usize).min(m.cells.len());
    for c in &mut m.cells[..used] {
        *c = match s.next() % 8 {
            0 => 1,
            1 => 255,
            2 => s.byte(),
            _ => 0,
        };
    }
    m
}

fn detections(s: &mut Stream, classes: usize) -> Box<Detections> {
    let mut d = boxed_default::<Detections>();
    d.count = s.size(MAX_DETECTIONS, 12) as u32;
    for item in d.items.iter_mut().take((d.count as usize).min(MAX_DETECTIONS)) {
        item.class_id = s.class(classes);
        item.confidence = s.unit();
        item.position_m = [s.f32(), s.f32(), s.f32()];
        item.pixels = s.next() as u32;
    }
    d
}

fn state(s: &mut Stream, classes: usize) -> Box<SemanticState> {
    let mut st = boxed_default::<SemanticState>();
    st.num_classes = match s.next() % 3 {
        0 => s.size(MAX_CLASSES, MAX_CLASSES) as u16,
        _ => classes as u16,
    };
    st.num_concepts = s.size(MAX_CONCEPTS, MAX_CONCEPTS) as u16;
    st.order_len = s.size(MAX_CLASSES, 8) as u16;
    st.targets_len = s.size(MAX_TARGETS, MAX_TARGETS) as u16;
    for i in 0..MAX_CLASSES {
        st.confidence[i] = s.unit();
        st.neediness[i] = s.unit();
        st.position_m[i] = [s.f32(), s.f32(), s.f32()];
        st.search_order[i] = s.class(classes);
    }
    for p in &mut st.concept_p {
        *p = s.unit();
    }
    for t in 0..MAX_TARGETS {
        st.targets[t] = s.class(classes);
        st.found_frame[t] = s.next() % 3;
    }
    st
}

fn basis(s: &mut Stream, small: usize) -> Box<BasisMaps> {
    let mut b = boxed_default::<BasisMaps>();
    b.width = s.size(MAX_MAP_SIDE, small) as u32;
    b.height = s.size(MAX_MAP_SIDE, small) as u32;
    b.num_values = s.size(MAX_TARGETS, MAX_TARGETS) as u16;
    b.num_explore = s.size(1, 1) as u16;
    b.num_costmaps = s.size(3, 3) as u16;
    b.episode_done = u32::from(s.next().is_multiple_of(4));
    b.num_absent = s.size(MAX_TARGETS, MAX_TARGETS) as u16;
    for t in 0..MAX_TARGETS {
        b.targets[t] = s.class(MAX_CLASSES);
        b.absent[t] = s.class(MAX_CLASSES);
        b.in_house[t] = s.unit();
    }
    let cells = (b.width as usize * b.height as usize).min(b.blocked.len());
    for c in 0..cells {
        b.blocked[c] = u8::from(s.next().is_multiple_of(5));
        b.looked[c] = s.byte();
    }
    for row in b.features.iter_mut().take(MAX_BASIS) {
        for v in &mut row[..cells] {
            *v = s.unit();
        }
    }
    b
}

/// The model, detection model and weights the bundled pipelines use.
struct Models {
    semantic: sarex_core::semantics::SemanticModel,
    detector: sarex_core::search::detector::DetectorModel,
    weights: sarex_policy_stage::Weights,
}

static MODELS: LazyLock<Models> = LazyLock::new(|| {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/models");
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    Models {
        semantic: sarex_core::semantics::SemanticModel::from_json_str(&read("household.json")).unwrap(),
        detector: sarex_core::search::detector::DetectorModel::from_json(&read("detector.json")).unwrap(),
        weights: sarex_policy_stage::Weights::from_json(&read("weights-lfd.json")).unwrap(),
    }
});

proptest! {
    #![proptest_config(sarex_fuzz::config(300))]

    /// `validate` answers on every receivable payload type, of any size.
    #[test]
    fn validate_never_panics(seed in any::<u64>()) {
        let s = &mut Stream(seed | 1);
        let _ = depth(s, 700).validate();
        let _ = segmentation(s, 700).validate();
        let _ = map(s, 600).validate();
        let _ = detections(s, MAX_CLASSES).validate();
        let _ = state(s, MAX_CLASSES).validate();
        let _ = basis(s, 600).validate();
        let _ = pose(s, 1 << 20).validate();
        let mut targets = boxed_default::<TargetEstimates>();
        targets.count = s.size(MAX_TARGETS, MAX_TARGETS) as u32;
        for t in &mut targets.items {
            (t.class_id, t.value, t.position_m) = (s.class(MAX_CLASSES), s.f32(), [s.f32(), s.f32(), s.f32()]);
        }
        let _ = targets.validate();
        let action = ActionCommand {
            action: s.byte(),
            status: s.byte(),
            num_targets: s.byte(),
            _reserved: 0,
            expected_value: s.f32(),
            targets: [s.class(64), s.class(64), s.class(64), s.class(64)],
            sweeps: s.next() as u32,
        };
        let _ = action.validate();
        let mut values = boxed_default::<ValueGrid>();
        values.width = s.size(MAX_MAP_SIDE, 600) as u32;
        values.height = s.size(MAX_MAP_SIDE, 600) as u32;
        let _ = values.validate();
        let mut truth = boxed_default::<WorldTruth>();
        truth.num_objects = s.size(256, 300) as u32;
        truth.num_furniture = s.size(16, 20) as u32;
        truth.num_classes = s.size(MAX_CLASSES, 70) as u32;
        for o in &mut truth.objects {
            (o.class_id, o.position_m) = (s.class(MAX_CLASSES), [s.f32(), s.f32(), s.f32()]);
        }
        for name in &mut truth.class_names {
            for b in name.iter_mut() {
                *b = s.byte();
            }
        }
        let _ = truth.validate();
    }

    /// The seg adapter's `detect` on a depth and a segmentation frame that validate.
    #[test]
    fn the_adapter_detects_in_any_valid_frames(seed in any::<u64>()) {
        let s = &mut Stream(seed | 1);
        let (d, f) = (depth(s, 48), segmentation(s, 48));
        if d.validate().is_ok() && f.validate().is_ok() {
            let params = sarex_seg_adapter::Params {
                stride: 1 + (s.next() % 3) as u32,
                ..Default::default()
            };
            if let Ok(found) = sarex_seg_adapter::detect(&params, &d, &f) {
                prop_assert!(found.len() <= MAX_DETECTIONS);
            }
        }
    }

    /// The semantic stage's fusion on detections that pass its receive check.
    #[test]
    fn the_semantic_stage_fuses_any_valid_detections(seeds in proptest::collection::vec(any::<u64>(), 1..6)) {
        let model = MODELS.semantic.clone();
        let m = model.objects.len();
        let mut fusion = sarex_semantic_stage::Fusion::new(model, 0.5, 2).unwrap();
        let mut out = boxed_default::<SemanticState>();
        for (frame, seed) in seeds.iter().enumerate() {
            let d = detections(&mut Stream(seed | 1), m + 2);
            if d.validate_classes(m).is_ok() {
                fusion.update(frame as u64, d.as_slice());
                fusion.state(&mut out);
                prop_assert!(out.validate().is_ok(), "the stage's own output validates: {:?}", out.validate());
            }
        }
    }

    /// The value map's look and basis on a map, a depth frame and a state that validate.
    #[test]
    fn the_value_map_takes_any_valid_map_depth_and_state(seed in any::<u64>()) {
        let s = &mut Stream(seed | 1);
        let (m, d) = (map(s, 40), depth(s, 32));
        let st = state(s, MODELS.semantic.objects.len());
        if m.validate().is_ok() && m.width >= 1 && m.height >= 1 {
            let params = sarex_valuemap_stage::Params::default();
            let mut mapper =
                sarex_valuemap_stage::ValueMapper::new(MODELS.semantic.clone(), params, MODELS.detector.clone()).unwrap();
            if d.validate().is_ok() {
                let _ = mapper.look(&d, 1, &m);
            }
            if st.validate().is_ok() {
                let mut out = boxed_default::<BasisMaps>();
                if mapper.basis(2, &st, &m, &mut out).is_ok() {
                    prop_assert!(out.validate().is_ok(), "the stage's own basis validates: {:?}", out.validate());
                }
            }
        }
    }

    /// The policy's step on a basis and a pose that validate.
    #[test]
    fn the_policy_steps_on_any_valid_basis_and_pose(seed in any::<u64>(), method in 0usize..3) {
        use sarex_policy_stage::{Method, Params, Policy};
        let s = &mut Stream(seed | 1);
        let b = basis(s, 24);
        let p = pose(s, (b.width as usize * b.height as usize).max(1));
        if b.validate().is_ok() && p.validate().is_ok() {
            let method = [Method::Lfd, Method::Greedy, Method::Frontier][method];
            let params = Params { method, ..Params::default() };
            let weights = method.needs_weights().then(|| MODELS.weights.clone());
            let mut policy = Policy::new(&params, weights, seed).unwrap();
            let _ = policy.step(&b, &p);
        }
    }
}
