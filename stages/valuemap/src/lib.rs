//! # The value-map stage
//!
//! For the search targets that are not found yet (at most K), builds the value maps V_i over
//! the occupancy map's cell centres from the fused detections (planar metric, eq. 3.5), the
//! costmaps from the exact distance transform of the map, and the basis φ = [V_1..V_K,
//! 1 − C_1..1 − C_H] normalised onto [−R_min, 1] (method.md §3). With a depth input it also
//! estimates each target's position over the sensor's field of view (a fixed grid of depth
//! pixels back-projected to 3-D, "3d" metric, the arg-max of eq. 3.6).

use std::collections::VecDeque;
use std::time::Duration;

use sarex_core::costmap::{self, Basis};
use sarex_core::semantics::SemanticModel;
use sarex_core::spatial::{self, Detection as SpatialDetection, GridSpec, Metric};
use sarex_ipc_types::{
    BasisMaps, CELL_FREE, CapacityError, DepthFrame, MAX_COSTMAPS, MAX_TARGETS, OccupancyMap, SemanticState,
    TargetEstimate, TargetEstimates, validate_capacity,
};
use sarex_stage_runtime::{Flow, Input, Output, Received, Runtime, RuntimeError, StageConfig};
use serde::Deserialize;

/// The stage's parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// The semantic model file (its spatial relations), relative to the pipeline file.
    pub model: String,
    /// Floor (m) on every relation's standard deviation.
    pub sigma_min: f64,
    /// Lower end of the basis range [−R_min, 1].
    pub r_min: f64,
    /// Costmap radii (m), one clearance basis function each (at most 3).
    pub radii_m: Vec<f64>,
    /// Most value maps K (at most 4).
    pub targets: usize,
    /// Field-of-view sampling: every `fov_stride`-th depth pixel in both directions.
    pub fov_stride: u32,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            model: "models/household.json".into(),
            sigma_min: spatial::DEFAULT_SIGMA_MIN,
            r_min: costmap::DEFAULT_R_MIN,
            radii_m: costmap::DEFAULT_RADII_M.to_vec(),
            targets: 2,
            fov_stride: 8,
        }
    }
}

/// Relations are evaluated within μ ± 8σ of each detection (see
/// [`SpatialModel::value_grid_support`](sarex_core::spatial::SpatialModel::value_grid_support)):
/// what lies beyond is below 1.3·10⁻¹⁴ of the term's peak, invisible in the `f32` basis.
pub const TAIL_SIGMAS: f64 = 8.0;

/// The fused detections of a semantic state, as the spatial model's detections.
pub fn detections(state: &SemanticState) -> Vec<SpatialDetection> {
    (0..usize::from(state.num_classes))
        .filter(|&i| state.confidence[i] > 0.0)
        .map(|i| SpatialDetection {
            class: i,
            position: state.position_m[i].map(f64::from),
            confidence: f64::from(state.confidence[i]).min(1.0),
        })
        .collect()
}

/// The targets still to be found, in the state's order, at most `k`.
pub fn open_targets(state: &SemanticState, k: usize) -> Vec<usize> {
    state
        .target_ids()
        .iter()
        .zip(&state.found_frame)
        .filter(|(_, f)| **f == u64::MAX)
        .map(|(&t, _)| usize::from(t))
        .take(k)
        .collect()
}

/// What a basis is a function of: the open targets, the fused detections (bit for bit) and
/// the map's cells.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BasisKey {
    targets: Vec<usize>,
    detections: Vec<(usize, [u64; 3], u64)>,
    map: (u32, u32, u32, u64),
}

impl BasisKey {
    /// The key of the basis for `state` over `map` with at most `k` value maps.
    pub fn new(state: &SemanticState, map: &OccupancyMap, k: usize) -> BasisKey {
        BasisKey {
            targets: open_targets(state, k),
            detections: detections(state)
                .iter()
                .map(|d| (d.class, d.position.map(f64::to_bits), d.confidence.to_bits()))
                .collect(),
            map: map_key(map),
        }
    }
}

/// The part of the basis that depends on the map alone: the free cells and the normalised
/// clearances. The simulator's map is static, so this is built once per map.
#[derive(Debug, Clone)]
pub struct MapBasis {
    key: (u32, u32, u32, u64),
    free: Vec<bool>,
    distance: Vec<f64>,
    clearances: Basis,
}

impl MapBasis {
    /// The distance transform and clearances of `map`.
    pub fn new(map: &OccupancyMap, params: &Params) -> Result<MapBasis, RuntimeError> {
        let (w, h) = (map.width as usize, map.height as usize);
        let occupied: Vec<bool> = map.cells[..w * h].iter().map(|&c| c != CELL_FREE).collect();
        let free: Vec<bool> = occupied.iter().map(|o| !o).collect();
        let stage = |e: &dyn std::fmt::Display| RuntimeError::Stage(e.to_string());
        let distance = costmap::distance_transform(w, h, &occupied, f64::from(map.resolution_m))
            .map_err(|e| stage(&e))?;
        let clearances = Basis::build(w, h, Vec::new(), &distance, &params.radii_m, &free, params.r_min)
            .map_err(|e| stage(&e))?;
        Ok(MapBasis {
            key: map_key(map),
            free,
            distance,
            clearances,
        })
    }

    /// Whether this was built from `map`.
    pub fn is_for(&self, map: &OccupancyMap) -> bool {
        self.key == map_key(map)
    }
}

/// Size, resolution and an FNV-1a checksum of the cells: cheap next to building a basis, and
/// any change shows.
fn map_key(map: &OccupancyMap) -> (u32, u32, u32, u64) {
    let cells = &map.cells[..(map.width * map.height) as usize];
    let checksum = cells.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &c| {
        (h ^ u64::from(c)).wrapping_mul(0x100_0000_01b3)
    });
    (map.width, map.height, map.resolution_m.to_bits(), checksum)
}

/// Builds the basis over `map` for the open targets of `state` (the stage's algorithm): the
/// value maps, normalised, followed by the map's clearances.
pub fn build_basis(
    model: &SemanticModel,
    params: &Params,
    state: &SemanticState,
    map: &OccupancyMap,
    map_basis: &MapBasis,
) -> Result<(Basis, Vec<usize>), RuntimeError> {
    let (w, h) = (map.width as usize, map.height as usize);
    let grid = GridSpec {
        width: w,
        height: h,
        resolution: f64::from(map.resolution_m),
        origin: [f64::from(map.origin_x_m), f64::from(map.origin_y_m)],
        z: 0.0,
    };
    let found = detections(state);
    let targets = open_targets(state, params.targets);
    let mut value_maps = Vec::with_capacity(targets.len());
    for &t in &targets {
        let values = model
            .spatial
            .value_grid_support(t, &grid, &found, Metric::Planar, params.sigma_min, TAIL_SIGMAS)
            .map_err(|e| RuntimeError::Stage(e.to_string()))?;
        value_maps.push((model.objects[t].clone(), values));
    }
    let mut basis = Basis::build(
        w,
        h,
        value_maps,
        &map_basis.distance,
        &[],
        &map_basis.free,
        params.r_min,
    )
    .map_err(|e| RuntimeError::Stage(e.to_string()))?;
    basis.names.extend(map_basis.clearances.names.iter().cloned());
    basis
        .features
        .extend(map_basis.clearances.features.iter().cloned());
    Ok((basis, targets))
}

/// Writes `basis` into the payload.
pub fn fill_basis(
    out: &mut BasisMaps,
    basis: &Basis,
    targets: &[usize],
    map: &OccupancyMap,
    done: bool,
) -> Result<(), CapacityError> {
    validate_capacity("value maps", targets.len(), MAX_TARGETS)?;
    validate_capacity("costmaps", basis.len() - targets.len(), MAX_COSTMAPS)?;
    let cells = basis.width * basis.height;
    out.width = basis.width as u32;
    out.height = basis.height as u32;
    out.num_values = targets.len() as u16;
    out.num_costmaps = (basis.len() - targets.len()) as u16;
    out.episode_done = u32::from(done);
    for (k, &t) in targets.iter().enumerate() {
        out.targets[k] = t as u16;
    }
    for s in 0..cells {
        out.blocked[s] = u8::from(map.cells[s] != CELL_FREE);
    }
    for (row, feature) in out.features.iter_mut().zip(&basis.features) {
        for (o, &v) in row[..cells].iter_mut().zip(feature) {
            *o = v as f32;
        }
    }
    Ok(())
}

/// Field-of-view target estimates: each open target's arg-max of V_i over the back-projected
/// depth pixels (every `stride`-th), "3d" metric.
pub fn fov_estimates(
    model: &SemanticModel,
    params: &Params,
    state: &SemanticState,
    depth: &DepthFrame,
    targets: &[usize],
) -> Vec<TargetEstimate> {
    let k = depth.intrinsics;
    let pose = depth.pose;
    let (sin, cos) = pose.yaw_rad.sin_cos();
    let stride = params.fov_stride.max(1) as usize;
    let mut points = Vec::new();
    for v in (0..k.height as usize).step_by(stride) {
        for u in (0..k.width as usize).step_by(stride) {
            let mm = depth.depth_mm[v * k.width as usize + u];
            if mm == 0 {
                continue;
            }
            let d = f64::from(mm) / 1000.0;
            let right = (u as f64 + 0.5 - f64::from(k.cx)) / f64::from(k.fx) * d;
            let down = (v as f64 + 0.5 - f64::from(k.cy)) / f64::from(k.fy) * d;
            points.push([
                pose.x_m + d * cos + right * sin,
                pose.y_m + d * sin - right * cos,
                pose.camera_height_m - down,
            ]);
        }
    }
    let found = detections(state);
    targets
        .iter()
        .filter_map(|&t| {
            let values = model
                .spatial
                .value_map(t, &points, &found, Metric::ThreeD, params.sigma_min)
                .ok()?;
            let best = spatial::argmax(&values)?;
            Some(TargetEstimate {
                class_id: t as u16,
                _reserved: 0,
                value: values[best] as f32,
                position_m: points[best].map(|v| v as f32),
            })
        })
        .collect()
}

/// Depth frames the stage keeps: with the one being received, the subscriber's borrow limit (4).
const DEPTHS_KEPT: usize = 3;

/// Of `kept` (oldest first), the one of `frame`; else the nearest: the newest older one, or the
/// oldest when every one kept is newer (the states lag by more than the ring holds).
fn frame_or_nearest<T>(kept: &VecDeque<T>, frame_of: impl Fn(&T) -> u64, frame: u64) -> Option<&T> {
    kept.iter().rev().find(|d| frame_of(d) <= frame).or(kept.front())
}

/// Runs the stage: one basis per semantic state (with the latest map).
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    let model = sarex_semantic_stage::load_model(&config.resolve(&params.model))?;
    let mut rt = Runtime::new(config)?;
    let mut state_in = Input::<SemanticState>::open(&mut rt, "state")?;
    let mut map_in = Input::<OccupancyMap>::open(&mut rt, "map")?;
    let mut depth_in = Input::<DepthFrame>::open_optional(&mut rt, "depth")?;
    let mut basis_out = Output::<BasisMaps>::create(&mut rt, "basis")?;
    let mut targets_out = Output::<TargetEstimates>::create(&mut rt, "targets")?;
    let mut map = None;
    // The newest few depth frames: a state's field-of-view estimate uses the depth of its own
    // frame (a newer one may have arrived while the state was being made).
    let mut depths: VecDeque<Received<DepthFrame>> = VecDeque::new();
    let mut pending = None;
    let mut cache: Option<(BasisKey, Basis, Vec<usize>)> = None;
    let mut rebuilt = 0u64;
    let mut map_basis: Option<MapBasis> = None;
    rt.run(Duration::from_millis(100), |rt| {
        if let Some(m) = map_in.latest(rt)? {
            map = Some(m);
        }
        if let Some(input) = depth_in.as_mut() {
            // (the kept samples plus the one being received stay within the borrow limit)
            while let Some(d) = input.receive(rt)? {
                depths.push_back(d);
                if depths.len() > DEPTHS_KEPT {
                    depths.pop_front();
                }
            }
        }
        if let Some(s) = state_in.latest(rt)? {
            pending = Some(s);
        }
        let (Some(state), Some(map)) = (pending.as_ref(), map.as_ref()) else {
            return Ok(Flow::Continue);
        };
        let stamp = state.stamp();
        let s = state.payload();
        let done = s.targets_len > 0 && open_targets(s, MAX_TARGETS).is_empty();
        // The basis depends only on the open targets, the fused detections and the map:
        // rebuild it when one of them changed, otherwise send the previous one again.
        let key = BasisKey::new(s, map.payload(), params.targets);
        if cache.as_ref().is_none_or(|(k, _, _)| *k != key) {
            if map_basis.as_ref().is_none_or(|m| !m.is_for(map.payload())) {
                map_basis = Some(MapBasis::new(map.payload(), &params)?);
            }
            let Some(map_part) = map_basis.as_ref() else {
                return Ok(Flow::Continue);
            };
            let (basis, targets) = build_basis(&model, &params, s, map.payload(), map_part)?;
            cache = Some((key, basis, targets));
            rebuilt += 1;
        }
        let Some((_, basis, targets)) = cache.as_ref() else {
            return Ok(Flow::Continue);
        };
        // (not zeroed: `fill_basis` writes every used cell of every used row, 0.3 MB of the
        // 7.6 MB payload at 128²)
        let mut out = basis_out.loan_recycled()?;
        fill_basis(out.payload_mut(), basis, targets, map.payload(), done)?;
        basis_out.send(rt, &stamp, out)?;
        rt.set_summary("basis_rebuilt", rebuilt.into());
        let depth = frame_or_nearest(&depths, |d| d.header().frame, state.header().frame);
        if let Some(d) = depth {
            let targets = cache.as_ref().map(|(_, _, t)| t.clone()).unwrap_or_default();
            let estimates = fov_estimates(&model, &params, s, d.payload(), &targets);
            targets_out.publish(rt, &stamp, |out| {
                validate_capacity("target estimates", estimates.len(), MAX_TARGETS)?;
                out.count = estimates.len() as u32;
                out.items[..estimates.len()].copy_from_slice(&estimates);
                Ok(())
            })?;
        }
        pending = None;
        Ok(Flow::Continue)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_gets_the_depth_of_its_own_frame_else_the_nearest_kept() {
        let kept: VecDeque<u64> = [4, 5, 6].into();
        let pick = |frame| frame_or_nearest(&kept, |&f| f, frame).copied();
        assert_eq!(pick(5), Some(5), "its own frame, though 6 is newer");
        assert_eq!(pick(9), Some(6), "its own is late: the newest older");
        assert_eq!(pick(2), Some(4), "all kept are newer: the oldest");
        assert_eq!(frame_or_nearest(&VecDeque::<u64>::new(), |&f| f, 3), None);
    }
}
