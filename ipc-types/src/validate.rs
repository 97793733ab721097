//! Checks a receiving stage runs before it trusts a sample, and the capacity checks of the
//! sending side.

use crate::payloads::*;
use crate::{
    CLASS_NAME_BYTES, MAX_BASIS, MAX_CLASSES, MAX_CONCEPTS, MAX_COSTMAPS, MAX_DETECTIONS, MAX_EXPLORE,
    MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH, MAX_MAP_SIDE, MAX_TARGETS, MAX_TRUTH_FURNITURE, MAX_TRUTH_OBJECTS,
    NO_CLASS,
};

/// Why a received sample is malformed. The stage counts it and drops it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PayloadError {
    /// A size or count field exceeds its fixed capacity.
    #[error("`{field}` = {value} exceeds the capacity {capacity}")]
    OverCapacity {
        /// The field.
        field: &'static str,
        /// Its value.
        value: usize,
        /// The capacity.
        capacity: usize,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("`{field}` is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A class id is outside the model's or labeller's range.
    #[error("`{field}`: class id {id} is out of range (< {limit})")]
    ClassOutOfRange {
        /// The field.
        field: &'static str,
        /// The id.
        id: u16,
        /// The exclusive limit.
        limit: usize,
    },
    /// A value is outside its documented domain.
    #[error("`{field}`: {what}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        what: &'static str,
    },
}

/// A send-side capacity overflow: the data does not fit the payload's fixed capacity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {requested} entries requested, capacity is {capacity}")]
pub struct CapacityError {
    /// What overflowed.
    pub what: &'static str,
    /// Entries asked for.
    pub requested: usize,
    /// The fixed capacity.
    pub capacity: usize,
}

/// Checks `requested ≤ capacity` for the sending side.
pub fn validate_capacity(what: &'static str, requested: usize, capacity: usize) -> Result<(), CapacityError> {
    if requested > capacity {
        return Err(CapacityError {
            what,
            requested,
            capacity,
        });
    }
    Ok(())
}

/// A payload that can check itself on receipt.
pub trait Validate {
    /// `Ok` when every field is within its capacity and domain.
    fn validate(&self) -> Result<(), PayloadError>;
}

fn capacity(field: &'static str, value: usize, capacity: usize) -> Result<(), PayloadError> {
    if value > capacity {
        return Err(PayloadError::OverCapacity {
            field,
            value,
            capacity,
        });
    }
    Ok(())
}

fn finite(field: &'static str, values: impl IntoIterator<Item = f64>) -> Result<(), PayloadError> {
    if values.into_iter().all(f64::is_finite) {
        Ok(())
    } else {
        Err(PayloadError::NonFinite { field })
    }
}

/// [`finite`] for the f32 arrays of the megabyte payloads, at memory speed: a value is finite
/// unless its exponent bits are all ones, and each block of [`FINITE_BLOCK`] values is counted
/// whole (a loop that vectorises, where stopping at the first bad value does not), so a bad
/// one still ends the check within a block.
fn finite_f32(field: &'static str, values: &[f32]) -> Result<(), PayloadError> {
    const EXPONENT: u32 = 0x7f80_0000;
    let bad = |block: &[f32]| {
        block
            .iter()
            .filter(|v| v.to_bits() & EXPONENT == EXPONENT)
            .count()
    };
    if values.chunks(FINITE_BLOCK).all(|block| bad(block) == 0) {
        Ok(())
    } else {
        Err(PayloadError::NonFinite { field })
    }
}

/// Values [`finite_f32`] counts at a time.
const FINITE_BLOCK: usize = 4096;

impl Validate for RobotPose {
    fn validate(&self) -> Result<(), PayloadError> {
        finite("pose", [self.x_m, self.y_m, self.yaw_rad, self.camera_height_m])
    }
}

impl Validate for CameraIntrinsics {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("intrinsics.width", self.width as usize, MAX_IMAGE_WIDTH)?;
        capacity("intrinsics.height", self.height as usize, MAX_IMAGE_HEIGHT)?;
        finite("intrinsics", [self.fx, self.fy, self.cx, self.cy].map(f64::from))?;
        if !(self.fx > 0.0 && self.fy > 0.0) {
            return Err(PayloadError::Invalid {
                field: "intrinsics",
                what: "focal lengths must be positive",
            });
        }
        Ok(())
    }
}

impl Validate for DepthFrame {
    fn validate(&self) -> Result<(), PayloadError> {
        self.intrinsics.validate()?;
        self.pose.validate()
    }
}

impl Validate for SegmentationFrame {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("width", self.width as usize, MAX_IMAGE_WIDTH)?;
        capacity("height", self.height as usize, MAX_IMAGE_HEIGHT)?;
        capacity("num_classes", self.num_classes as usize, MAX_CLASSES)?;
        let used = (self.width * self.height) as usize;
        let limit = self.num_classes as usize;
        // An id other than NO_CLASS at least `limit`, in one compare: NO_CLASS (u16::MAX)
        // wraps to 0 under + 1, and `limit` ≤ MAX_CLASSES fits a u16. Counted a block at a
        // time, which vectorises, as `finite_f32` does; the first bad id is looked for only
        // when there is one.
        const _: () = assert!(NO_CLASS == u16::MAX);
        let bad = |id: u16| id.wrapping_add(1) > limit as u16;
        let ids = &self.class_id[..used];
        if ids
            .chunks(FINITE_BLOCK)
            .all(|block| block.iter().filter(|&&id| bad(id)).count() == 0)
        {
            return Ok(());
        }
        match ids.iter().find(|&&id| bad(id)) {
            Some(&id) => Err(PayloadError::ClassOutOfRange {
                field: "class_id",
                id,
                limit,
            }),
            None => Ok(()),
        }
    }
}

impl Validate for OccupancyMap {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("width", self.width as usize, MAX_MAP_SIDE)?;
        capacity("height", self.height as usize, MAX_MAP_SIDE)?;
        finite(
            "map",
            [self.resolution_m, self.origin_x_m, self.origin_y_m].map(f64::from),
        )?;
        if self.width == 0 || self.height == 0 {
            return Err(PayloadError::Invalid {
                field: "map",
                what: "empty grid",
            });
        }
        // (compared as the f32 a map holds: the sensor's 0.01 m is the f32 nearest 0.01)
        if !(crate::MIN_CELL_SIDE_M as f32..=crate::MAX_CELL_SIDE_M as f32).contains(&self.resolution_m) {
            return Err(PayloadError::Invalid {
                field: "resolution_m",
                what: "a cell side outside [MIN_CELL_SIDE_M, MAX_CELL_SIDE_M] (0.01 to 1 m)",
            });
        }
        Ok(())
    }
}

/// `name` as a NUL-padded [`CLASS_NAME_BYTES`]-byte string, cut at the last character
/// boundary that fits.
pub fn class_name_bytes(name: &str) -> [u8; CLASS_NAME_BYTES] {
    let mut end = name.len().min(CLASS_NAME_BYTES);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0; CLASS_NAME_BYTES];
    bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
    bytes
}

/// The name in a NUL-padded byte string: up to the first NUL; `None` if that is not UTF-8.
fn padded_str(bytes: &[u8]) -> Option<&str> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..end]).ok()
}

impl WorldTruth {
    /// The used objects.
    pub fn objects(&self) -> &[TruthObject] {
        &self.objects[..(self.num_objects as usize).min(MAX_TRUTH_OBJECTS)]
    }

    /// The used furniture.
    pub fn furniture(&self) -> &[TruthFurniture] {
        &self.furniture[..(self.num_furniture as usize).min(MAX_TRUTH_FURNITURE)]
    }

    /// The name of class `id`; `None` past `num_classes` or for a name that is not UTF-8.
    pub fn class_name(&self, id: u16) -> Option<&str> {
        let used = (self.num_classes as usize).min(MAX_CLASSES);
        self.class_names[..used]
            .get(usize::from(id))
            .and_then(|b| padded_str(b))
    }

    /// Sets the objects: the first [`MAX_TRUTH_OBJECTS`] are kept, `total_objects` counts all.
    pub fn set_objects(&mut self, objects: &[TruthObject]) {
        let kept = objects.len().min(MAX_TRUTH_OBJECTS);
        self.objects[..kept].copy_from_slice(&objects[..kept]);
        self.num_objects = kept as u32;
        self.total_objects = u32::try_from(objects.len()).unwrap_or(u32::MAX);
    }

    /// Sets the furniture: the first [`MAX_TRUTH_FURNITURE`] are kept, `total_furniture`
    /// counts all.
    pub fn set_furniture(&mut self, furniture: &[TruthFurniture]) {
        let kept = furniture.len().min(MAX_TRUTH_FURNITURE);
        self.furniture[..kept].copy_from_slice(&furniture[..kept]);
        self.num_furniture = kept as u32;
        self.total_furniture = u32::try_from(furniture.len()).unwrap_or(u32::MAX);
    }

    /// Sets the class names (each cut to [`CLASS_NAME_BYTES`], see [`class_name_bytes`]).
    ///
    /// # Errors
    /// More than [`MAX_CLASSES`] names; nothing is written then.
    pub fn set_class_names<S: AsRef<str>>(&mut self, names: &[S]) -> Result<(), CapacityError> {
        validate_capacity("class names", names.len(), MAX_CLASSES)?;
        for (slot, name) in self.class_names.iter_mut().zip(names) {
            *slot = class_name_bytes(name.as_ref());
        }
        self.num_classes = names.len() as u32;
        Ok(())
    }
}

impl Validate for WorldTruth {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("num_objects", self.num_objects as usize, MAX_TRUTH_OBJECTS)?;
        capacity(
            "num_objects",
            self.num_objects as usize,
            self.total_objects as usize,
        )?;
        capacity("num_furniture", self.num_furniture as usize, MAX_TRUTH_FURNITURE)?;
        capacity(
            "num_furniture",
            self.num_furniture as usize,
            self.total_furniture as usize,
        )?;
        let classes = self.num_classes as usize;
        capacity("num_classes", classes, MAX_CLASSES)?;
        if self.class_names[..classes]
            .iter()
            .any(|b| padded_str(b).is_none())
        {
            return Err(PayloadError::Invalid {
                field: "class_names",
                what: "a name is not UTF-8",
            });
        }
        let ids = self
            .objects()
            .iter()
            .map(|o| ("objects.class_id", o.class_id))
            .chain(
                self.furniture()
                    .iter()
                    .map(|f| ("furniture.class_id", f.class_id)),
            );
        for (field, id) in ids {
            if usize::from(id) >= classes {
                return Err(PayloadError::ClassOutOfRange {
                    field,
                    id,
                    limit: classes,
                });
            }
        }
        finite(
            "objects.position_m",
            self.objects().iter().flat_map(|o| o.position_m.map(f64::from)),
        )?;
        finite(
            "furniture",
            self.furniture()
                .iter()
                .flat_map(|f| [f.height_m, f.min_m[0], f.min_m[1], f.max_m[0], f.max_m[1]].map(f64::from)),
        )
    }
}

impl Detections {
    /// The used detections.
    pub fn as_slice(&self) -> &[Detection] {
        &self.items[..(self.count as usize).min(MAX_DETECTIONS)]
    }

    /// Replaces the contents with `detections`, checking the capacity.
    pub fn set(&mut self, detections: &[Detection]) -> Result<(), CapacityError> {
        validate_capacity("detections", detections.len(), MAX_DETECTIONS)?;
        self.items[..detections.len()].copy_from_slice(detections);
        self.count = detections.len() as u32;
        Ok(())
    }

    /// Checks against a model of `num_classes` classes.
    pub fn validate_classes(&self, num_classes: usize) -> Result<(), PayloadError> {
        self.validate()?;
        if let Some(d) = self
            .as_slice()
            .iter()
            .find(|d| usize::from(d.class_id) >= num_classes)
        {
            return Err(PayloadError::ClassOutOfRange {
                field: "detections",
                id: d.class_id,
                limit: num_classes,
            });
        }
        Ok(())
    }
}

impl Validate for Detections {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("count", self.count as usize, MAX_DETECTIONS)?;
        for d in self.as_slice() {
            finite("detections.position_m", d.position_m.map(f64::from))?;
            if !(0.0..=1.0).contains(&d.confidence) {
                return Err(PayloadError::Invalid {
                    field: "detections.confidence",
                    what: "outside [0, 1]",
                });
            }
        }
        Ok(())
    }
}

impl SemanticState {
    /// The used search order.
    pub fn order(&self) -> &[u16] {
        &self.search_order[..usize::from(self.order_len).min(MAX_CLASSES)]
    }

    /// The used targets.
    pub fn target_ids(&self) -> &[u16] {
        &self.targets[..usize::from(self.targets_len).min(MAX_TARGETS)]
    }
}

impl Validate for SemanticState {
    fn validate(&self) -> Result<(), PayloadError> {
        let m = usize::from(self.num_classes);
        capacity("num_classes", m, MAX_CLASSES)?;
        capacity("num_concepts", usize::from(self.num_concepts), MAX_CONCEPTS)?;
        capacity("order_len", usize::from(self.order_len), m)?;
        capacity("targets_len", usize::from(self.targets_len), MAX_TARGETS)?;
        finite("confidence", self.confidence[..m].iter().map(|&v| f64::from(v)))?;
        finite(
            "position_m",
            self.position_m[..m].iter().flatten().map(|&v| f64::from(v)),
        )?;
        for (field, ids) in [("search_order", self.order()), ("targets", self.target_ids())] {
            if let Some(&id) = ids.iter().find(|&&id| usize::from(id) >= m) {
                return Err(PayloadError::ClassOutOfRange { field, id, limit: m });
            }
        }
        Ok(())
    }
}

impl BasisMaps {
    /// Number of used basis functions.
    pub fn len(&self) -> usize {
        usize::from(self.num_values) + usize::from(self.num_explore) + usize::from(self.num_costmaps)
    }

    /// Index of the exploration row, if there is one.
    pub fn explore_row(&self) -> Option<usize> {
        (self.num_explore > 0).then_some(usize::from(self.num_values))
    }

    /// The class ids declared absent so far.
    pub fn absent_ids(&self) -> &[u16] {
        &self.absent[..usize::from(self.num_absent).min(self.absent.len())]
    }

    /// True when there is no basis function.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Used cells per basis function.
    pub fn cells(&self) -> usize {
        (self.width * self.height) as usize
    }
}

impl Validate for BasisMaps {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("width", self.width as usize, MAX_MAP_SIDE)?;
        capacity("height", self.height as usize, MAX_MAP_SIDE)?;
        capacity("num_values", usize::from(self.num_values), MAX_TARGETS)?;
        capacity("num_costmaps", usize::from(self.num_costmaps), MAX_COSTMAPS)?;
        capacity("num_explore", usize::from(self.num_explore), MAX_EXPLORE)?;
        capacity("num_absent", usize::from(self.num_absent), MAX_TARGETS)?;
        capacity("basis", self.len(), MAX_BASIS)?;
        let cells = self.cells();
        self.features[..self.len()]
            .iter()
            .try_for_each(|f| finite_f32("features", &f[..cells]))
    }
}

impl Validate for TargetEstimates {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("count", self.count as usize, MAX_TARGETS)
    }
}

impl Validate for ActionCommand {
    fn validate(&self) -> Result<(), PayloadError> {
        if self.action > 3 {
            return Err(PayloadError::Invalid {
                field: "action",
                what: "not one of 0..=3",
            });
        }
        if self.status > STATUS_IDLE {
            return Err(PayloadError::Invalid {
                field: "status",
                what: "unknown status",
            });
        }
        capacity("num_targets", usize::from(self.num_targets), MAX_TARGETS)?;
        finite("expected_value", [f64::from(self.expected_value)])
    }
}

impl ValueGrid {
    /// Used cells.
    pub fn cells(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

impl Validate for ValueGrid {
    fn validate(&self) -> Result<(), PayloadError> {
        capacity("width", self.width as usize, MAX_MAP_SIDE)?;
        capacity("height", self.height as usize, MAX_MAP_SIDE)?;
        let cells = self.cells();
        finite_f32("values", &self.values[..cells])?;
        if self.policy[..cells].iter().any(|&a| a > 3 && a != NO_ACTION) {
            return Err(PayloadError::Invalid {
                field: "policy",
                what: "an entry is neither an action 0..=3 nor NO_ACTION",
            });
        }
        Ok(())
    }
}

impl Validate for StageStats {
    fn validate(&self) -> Result<(), PayloadError> {
        if self.inputs as usize > crate::MAX_STATS_INPUTS {
            return Err(PayloadError::Invalid {
                field: "inputs",
                what: "more than MAX_STATS_INPUTS",
            });
        }
        finite("rate_hz", [self.rate_hz])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bulk check says what `f32::is_finite` says of every value: every exponent (with
    /// sign, zero and non-zero mantissas) alone, and each special value at the edges of the
    /// blocks of a longer array of finite ones.
    #[test]
    fn the_bulk_finite_check_agrees_with_is_finite() {
        for exponent in 0..256u32 {
            for mantissa in [0, 1, 0x40_0000, 0x7f_ffff, 0x12_3456] {
                for sign in [0, 1u32 << 31] {
                    let v = f32::from_bits(sign | exponent << 23 | mantissa);
                    assert_eq!(finite_f32("v", &[v]).is_ok(), v.is_finite(), "{:#x}", v.to_bits());
                }
            }
        }
        let n = 2 * FINITE_BLOCK + 3;
        let mut values: Vec<f32> = (0..n).map(|i| i as f32 * 0.37 - 900.0).collect();
        assert!(finite_f32("v", &values).is_ok());
        assert!(finite_f32("v", &[]).is_ok());
        let edges = [
            0,
            1,
            FINITE_BLOCK - 1,
            FINITE_BLOCK,
            FINITE_BLOCK + 1,
            2 * FINITE_BLOCK,
            n - 1,
        ];
        for at in edges {
            for special in [
                f32::NAN,
                -f32::NAN,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::MAX,
                -0.0,
                f32::MIN_POSITIVE / 4.0,
            ] {
                let was = std::mem::replace(&mut values[at], special);
                assert_eq!(
                    finite_f32("v", &values).is_ok(),
                    special.is_finite(),
                    "{special} at {at}"
                );
                values[at] = was;
            }
        }
    }

    /// Found by the payload fuzz target: a map of cells of `f32::MIN_POSITIVE` metres
    /// validated, and the value map, working per metre of view, allocated 23 GB on it. The
    /// cell side is bounded to what a sensor may publish, 1 cm to 1 m.
    #[test]
    fn a_map_of_cells_finer_than_a_centimetre_or_coarser_than_a_metre_is_malformed() {
        let mut map = crate::boxed_default::<OccupancyMap>();
        (map.width, map.height) = (16, 16);
        for (side, ok) in [
            (f32::MIN_POSITIVE, false),
            (0.009, false),
            (0.01, true),
            (0.125, true),
            (1.0, true),
            (1.01, false),
            (f32::INFINITY, false),
            (f32::NAN, false),
        ] {
            map.resolution_m = side;
            assert_eq!(map.validate().is_ok(), ok, "cell side {side}");
        }
    }

    /// Every class id against a few class counts in a one-pixel frame, and the ids near the
    /// limits (and a spread of others) at the end of a full frame: a segmentation frame is
    /// malformed exactly when an id other than NO_CLASS is at least the class count, and the
    /// error names that id.
    #[test]
    fn a_segmentation_frame_is_malformed_exactly_where_an_id_is_out_of_range() {
        let mut frame = crate::boxed_default::<SegmentationFrame>();
        let near: Vec<u16> = (0..=130)
            .chain((0..=u16::MAX).step_by(997))
            .chain(65_530..=u16::MAX)
            .collect();
        for limit in [0u32, 1, 3, 50, MAX_CLASSES as u32] {
            frame.num_classes = limit;
            for (width, height, ids) in [(1, 1, (0..=u16::MAX).collect()), (320, 240, near.clone())] {
                (frame.width, frame.height) = (width, height);
                let last = (width * height) as usize - 1;
                frame.class_id[..last].fill(NO_CLASS);
                for id in ids {
                    frame.class_id[last] = id;
                    let bad = id != NO_CLASS && u32::from(id) >= limit;
                    match frame.validate() {
                        Ok(()) => assert!(!bad, "id {id}, {limit} classes"),
                        Err(PayloadError::ClassOutOfRange { id: named, .. }) => {
                            assert!(bad && named == id, "id {id}, {limit} classes")
                        }
                        Err(e) => panic!("id {id}, {limit} classes: {e}"),
                    }
                }
            }
        }
    }

    #[test]
    fn a_nan_pose_and_an_out_of_range_class_are_malformed() {
        let pose = RobotPose {
            x_m: f64::NAN,
            ..RobotPose::default()
        };
        assert!(matches!(pose.validate(), Err(PayloadError::NonFinite { .. })));
        let mut d = Detections {
            count: 0,
            _reserved: 0,
            items: [Detection::default(); MAX_DETECTIONS],
        };
        d.set(&[Detection {
            class_id: 40,
            confidence: 0.5,
            ..Detection::default()
        }])
        .unwrap();
        assert!(d.validate().is_ok());
        assert!(matches!(
            d.validate_classes(29),
            Err(PayloadError::ClassOutOfRange { id: 40, .. })
        ));
        d.count = 1000;
        assert!(matches!(d.validate(), Err(PayloadError::OverCapacity { .. })));
    }

    #[test]
    fn a_value_grid_with_a_bad_action_or_a_nan_is_malformed() {
        let mut g = crate::boxed_default::<ValueGrid>();
        g.width = 3;
        g.height = 2;
        g.policy[..6].copy_from_slice(&[0, 1, 2, 3, NO_ACTION, 0]);
        assert!(g.validate().is_ok());
        g.policy[5] = 4;
        assert!(matches!(
            g.validate(),
            Err(PayloadError::Invalid { field: "policy", .. })
        ));
        g.policy[5] = 0;
        g.values[2] = f32::NAN;
        assert!(matches!(g.validate(), Err(PayloadError::NonFinite { .. })));
        g.values[2] = 0.0;
        g.width = 513;
        assert!(matches!(g.validate(), Err(PayloadError::OverCapacity { .. })));
    }

    /// `WorldTruth` as `#[repr(C)]` lays it out: what a reader of the shared memory in another
    /// language relies on (the recording codec has its own layout, `sarex-record::codec`).
    #[test]
    fn world_truth_layout_is_stable() {
        use core::mem::{align_of, offset_of, size_of};
        assert_eq!(size_of::<TruthObject>(), 16);
        assert_eq!(offset_of!(TruthObject, position_m), 4);
        assert_eq!(size_of::<TruthFurniture>(), 24);
        assert_eq!(offset_of!(TruthFurniture, height_m), 4);
        assert_eq!(offset_of!(TruthFurniture, min_m), 8);
        assert_eq!(offset_of!(TruthFurniture, max_m), 16);
        assert_eq!(offset_of!(WorldTruth, num_objects), 4);
        assert_eq!(offset_of!(WorldTruth, num_classes), 16);
        assert_eq!(offset_of!(WorldTruth, objects), 24);
        assert_eq!(offset_of!(WorldTruth, furniture), 24 + 16 * MAX_TRUTH_OBJECTS);
        assert_eq!(
            offset_of!(WorldTruth, class_names),
            24 + 16 * MAX_TRUTH_OBJECTS + 24 * MAX_TRUTH_FURNITURE
        );
        assert_eq!(
            size_of::<WorldTruth>(),
            24 + 16 * MAX_TRUTH_OBJECTS + 24 * MAX_TRUTH_FURNITURE + CLASS_NAME_BYTES * MAX_CLASSES
        );
        assert_eq!(align_of::<WorldTruth>(), 4);
    }

    #[test]
    fn world_truth_keeps_what_fits_and_counts_the_rest() {
        let mut truth = crate::boxed_default::<WorldTruth>();
        let long = format!("{}é", "a".repeat(31));
        truth
            .set_class_names(&["cup", "cutting_board", long.as_str()])
            .unwrap();
        assert_eq!(truth.class_name(1), Some("cutting_board"));
        // 33 bytes, a two-byte character across the 32nd: cut before it
        assert_eq!(truth.class_name(2), Some("a".repeat(31).as_str()));
        assert_eq!(truth.class_name(3), None);
        let objects: Vec<TruthObject> = (0..MAX_TRUTH_OBJECTS + 5)
            .map(|i| TruthObject {
                class_id: (i % 2) as u16,
                position_m: [i as f32, 1.0, 0.5],
                ..TruthObject::default()
            })
            .collect();
        truth.set_objects(&objects);
        assert_eq!(truth.objects().len(), MAX_TRUTH_OBJECTS);
        assert_eq!(truth.total_objects as usize, MAX_TRUTH_OBJECTS + 5);
        assert_eq!(truth.objects()[7], objects[7]);
        assert!(truth.validate().is_ok());
        truth.objects[3].class_id = 3;
        assert!(matches!(
            truth.validate(),
            Err(PayloadError::ClassOutOfRange { id: 3, limit: 3, .. })
        ));
        truth.objects[3].class_id = 0;
        truth.objects[4].position_m[2] = f32::INFINITY;
        assert!(matches!(truth.validate(), Err(PayloadError::NonFinite { .. })));
        truth.objects[4].position_m[2] = 0.0;
        truth.total_objects = 10;
        assert!(matches!(truth.validate(), Err(PayloadError::OverCapacity { .. })));
        truth.total_objects = MAX_TRUTH_OBJECTS as u32;
        truth.class_names[0][0] = 0xff;
        assert!(matches!(truth.validate(), Err(PayloadError::Invalid { .. })));
        let too_many = vec!["x"; MAX_CLASSES + 1];
        assert!(truth.set_class_names(&too_many).is_err());
    }

    #[test]
    fn the_sending_side_reports_an_overflow() {
        let mut d = Detections {
            count: 0,
            _reserved: 0,
            items: [Detection::default(); MAX_DETECTIONS],
        };
        let many = vec![Detection::default(); MAX_DETECTIONS + 1];
        let err = d.set(&many).unwrap_err();
        assert_eq!(
            (err.requested, err.capacity),
            (MAX_DETECTIONS + 1, MAX_DETECTIONS)
        );
        assert_eq!(d.count, 0, "nothing written on overflow");
    }
}
