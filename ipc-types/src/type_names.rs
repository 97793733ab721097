//! Each payload's type name, once: the name iceoryx2 services and MCAP schemas carry, which
//! the pipeline's port contract (`sarex-pipeline`'s kinds), the recording codec and the
//! Foxglove view use. The `#[type_name]` attribute of each payload's `ZeroCopySend` derive
//! must be a literal; a test here checks that every one equals its constant.

/// A payload type with its type name as a constant.
pub trait TypeName {
    /// The type name, `sarex/Name/vN`.
    const TYPE_NAME: &'static str;
}

macro_rules! type_names {
    ($($(#[$doc:meta])* $constant:ident = $ty:ident, $name:literal;)*) => {
        $(
            $(#[$doc])*
            pub const $constant: &str = $name;
            impl TypeName for crate::$ty {
                const TYPE_NAME: &'static str = $constant;
            }
        )*
        /// Every payload's type name, in declaration order.
        pub const ALL: &[&str] = &[$($constant),*];

        #[cfg(test)]
        mod tests {
            #[test]
            fn every_constant_is_its_payload_s_declared_type_name() {
                use iceoryx2::prelude::ZeroCopySend;
                $(
                    // SAFETY: `type_name` only returns the `#[type_name]` literal.
                    let declared = unsafe { <crate::$ty as ZeroCopySend>::type_name() };
                    assert_eq!(declared, super::$constant, stringify!($ty));
                )*
            }
        }
    };
}

type_names! {
    /// [`crate::DepthFrame`].
    DEPTH_FRAME = DepthFrame, "sarex/DepthFrame/v1";
    /// [`crate::SegmentationFrame`].
    SEGMENTATION_FRAME = SegmentationFrame, "sarex/SegmentationFrame/v1";
    /// [`crate::RobotPose`].
    ROBOT_POSE = RobotPose, "sarex/RobotPose/v1";
    /// [`crate::OccupancyMap`].
    OCCUPANCY_MAP = OccupancyMap, "sarex/OccupancyMap/v1";
    /// [`crate::WorldTruth`].
    WORLD_TRUTH = WorldTruth, "sarex/WorldTruth/v1";
    /// [`crate::Detections`].
    DETECTIONS = Detections, "sarex/Detections/v1";
    /// [`crate::SemanticState`].
    SEMANTIC_STATE = SemanticState, "sarex/SemanticState/v1";
    /// [`crate::BasisMaps`].
    BASIS_MAPS = BasisMaps, "sarex/BasisMaps/v2";
    /// [`crate::TargetEstimates`].
    TARGET_ESTIMATES = TargetEstimates, "sarex/TargetEstimates/v1";
    /// [`crate::ActionCommand`].
    ACTION_COMMAND = ActionCommand, "sarex/ActionCommand/v1";
    /// [`crate::ValueGrid`].
    VALUE_GRID = ValueGrid, "sarex/ValueGrid/v1";
    /// [`crate::StageStats`].
    STAGE_STATS = StageStats, "sarex/StageStats/v2";
}
