//! The `segmentation-adapter` kind's contract: its ports and parameters (read by
//! `sarex check`; the stage opens its ports through these constants). The parameters are
//! [`crate::Params`].

use sarex_ipc_types::{DepthFrame, Detections, MAX_PIXELS, SegmentationFrame};
use sarex_stage_runtime::kind::{InputPort, KindSpec, OutputPort, POSITIVE, PROBABILITY, float, int, param};

/// The kind's name in a pipeline file.
pub const NAME: &str = "segmentation-adapter";

/// The depth image.
pub const DEPTH: InputPort<DepthFrame> = InputPort::new("depth", true);
/// The per-pixel class labels of the same frame.
pub const SEGMENTATION: InputPort<SegmentationFrame> = InputPort::new("segmentation", true);
/// The objects seen, in the map frame.
pub const DETECTIONS: OutputPort<Detections> = OutputPort::new("detections");

/// The kind.
pub const KIND: KindSpec = KindSpec {
    name: NAME,
    summary: "depth and per-pixel labels to object detections in the map frame",
    inputs: &[DEPTH.spec(), SEGMENTATION.spec()],
    outputs: &[DETECTIONS.spec()],
    params: &[
        param("min_pixels", int(0, MAX_PIXELS as i64)),
        param("stride", int(1, 64)),
        param("max_depth_m", float(POSITIVE)),
        param("min_confidence", float(PROBABILITY)),
    ],
    required_unless: &[],
    together: None,
};

#[cfg(test)]
mod tests {
    #[test]
    fn the_kind_declares_exactly_the_params_the_stage_reads() {
        assert_eq!(super::KIND.check_params::<crate::Params>(), Ok(()));
    }
}
