//! # The segmentation-result adapter stage
//!
//! Turns a per-pixel segmentation result (class id and confidence, as an external 3-D
//! semantic labeller outputs it) and the depth image of the same frame into object
//! detections: every labelled pixel with a depth return is back-projected through the pinhole
//! intrinsics and the camera pose into the map frame, and pixels are grouped per class; a
//! class with at least `min_pixels` pixels and a mean pixel confidence of at least
//! `min_confidence` becomes one detection at the centroid of its points, with that mean
//! confidence.
//!
//! Frames: the camera looks horizontally along the robot's yaw from `camera_height_m`; image
//! x grows to the right and y downwards. A pixel (u, v) with depth d (along the optical axis)
//! is, in the camera frame, right = (u − cx)/fx · d, down = (v − cy)/fy · d, forward = d, and
//! in the map frame x = x_r + forward·cos ψ + right·sin ψ, y = y_r + forward·sin ψ − right·cos ψ,
//! z = h − down.

pub mod kind;

use std::time::Duration;

use sarex_ipc_types::{
    CapacityError, DepthFrame, Detection, MAX_CLASSES, MAX_DETECTIONS, NO_CLASS, SegmentationFrame,
};
use sarex_stage_runtime::{Flow, Runtime, RuntimeError, StageConfig};
use serde::Deserialize;

/// The stage's parameters (`[stages.NAME.params]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Fewest pixels a class needs to count as detected.
    pub min_pixels: u32,
    /// Use every `stride`-th pixel in both directions (1 = all).
    pub stride: u32,
    /// Ignore returns beyond this depth (m).
    pub max_depth_m: f64,
    /// Drop a class whose mean pixel confidence is below this (a labeller's scattered
    /// confusions form low-confidence ghost classes).
    pub min_confidence: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            min_pixels: 8,
            stride: 2,
            max_depth_m: 6.0,
            min_confidence: 0.6,
        }
    }
}

/// Per-class accumulation of back-projected pixels.
#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    sum: [f64; 3],
    confidence: f64,
    pixels: u32,
}

/// Back-projects `depth` labelled by `segmentation` into per-class detections (the stage's
/// algorithm, without IPC). Returns the detections sorted by class id.
pub fn detect(
    params: &Params,
    depth: &DepthFrame,
    segmentation: &SegmentationFrame,
) -> Result<Vec<Detection>, CapacityError> {
    let k = depth.intrinsics;
    let (w, h) = (
        k.width.min(segmentation.width) as usize,
        k.height.min(segmentation.height) as usize,
    );
    let pose = depth.pose;
    let (sin, cos) = pose.yaw_rad.sin_cos();
    let stride = params.stride.max(1) as usize;
    let max_mm = params.max_depth_m * 1000.0;
    let mut acc = [Accumulator::default(); MAX_CLASSES];
    for v in (0..h).step_by(stride) {
        for u in (0..w).step_by(stride) {
            let i = v * k.width as usize + u;
            let j = v * segmentation.width as usize + u;
            let class = segmentation.class_id[j];
            let mm = depth.depth_mm[i];
            if class == NO_CLASS || usize::from(class) >= MAX_CLASSES || mm == 0 || f64::from(mm) > max_mm {
                continue;
            }
            let d = f64::from(mm) / 1000.0;
            let right = (u as f64 + 0.5 - f64::from(k.cx)) / f64::from(k.fx) * d;
            let down = (v as f64 + 0.5 - f64::from(k.cy)) / f64::from(k.fy) * d;
            let point = [
                pose.x_m + d * cos + right * sin,
                pose.y_m + d * sin - right * cos,
                pose.camera_height_m - down,
            ];
            let a = &mut acc[usize::from(class)];
            for (s, p) in a.sum.iter_mut().zip(point) {
                *s += p;
            }
            a.confidence += f64::from(segmentation.confidence[j]) / 255.0;
            a.pixels += 1;
        }
    }
    let detections: Vec<Detection> = acc
        .iter()
        .enumerate()
        .filter(|(_, a)| {
            a.pixels >= params.min_pixels.max(1)
                && a.confidence / f64::from(a.pixels) >= params.min_confidence
        })
        .map(|(class, a)| {
            let n = f64::from(a.pixels);
            Detection {
                class_id: class as u16,
                _reserved: 0,
                confidence: (a.confidence / n).clamp(0.0, 1.0) as f32,
                position_m: a.sum.map(|s| (s / n) as f32),
                pixels: a.pixels,
            }
        })
        .collect();
    sarex_ipc_types::validate_capacity("detections", detections.len(), MAX_DETECTIONS)?;
    Ok(detections)
}

/// Runs the stage: waits for a depth and a segmentation frame of the same frame index,
/// publishes their detections.
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    let mut rt = Runtime::new(config)?;
    let mut depth_in = kind::DEPTH.open(&mut rt)?;
    let mut seg_in = kind::SEGMENTATION.open(&mut rt)?;
    let mut out = kind::DETECTIONS.create(&mut rt)?;
    let mut depth = None;
    let mut segmentation = None;
    rt.run(Duration::from_millis(100), |rt| {
        if let Some(d) = depth_in.latest(rt)? {
            depth = Some(d);
        }
        if let Some(s) = seg_in.latest(rt)? {
            segmentation = Some(s);
        }
        let ready =
            matches!((&depth, &segmentation), (Some(d), Some(s)) if d.header().frame == s.header().frame);
        if ready && let (Some(d), Some(s)) = (depth.take(), segmentation.take()) {
            let stamp = d.stamp();
            let found = detect(&params, d.payload(), s.payload())?;
            out.publish(rt, &stamp, |payload| payload.set(&found))?;
        }
        Ok(Flow::Continue)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarex_ipc_types::{CameraIntrinsics, RobotPose};

    fn boxed<T>(f: impl FnOnce() -> T) -> Box<T> {
        Box::new(f())
    }

    #[test]
    fn a_wall_of_one_class_straight_ahead_is_detected_at_its_centroid() {
        // 40 x 30 image, a flat surface 2 m ahead fills the middle 10 x 10 pixels, class 5;
        // the robot at (1, 1) facing +y (yaw pi/2), camera 0.8 m high.
        let (w, h) = (40u32, 30u32);
        let intrinsics = CameraIntrinsics {
            width: w,
            height: h,
            fx: 20.0,
            fy: 20.0,
            cx: 20.0,
            cy: 15.0,
        };
        let pose = RobotPose {
            x_m: 1.0,
            y_m: 1.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            camera_height_m: 0.8,
            ..RobotPose::default()
        };
        let mut depth = boxed(|| DepthFrame {
            intrinsics,
            pose,
            depth_mm: [0; sarex_ipc_types::MAX_PIXELS],
        });
        let mut seg = boxed(|| SegmentationFrame {
            width: w,
            height: h,
            num_classes: 10,
            _reserved: 0,
            class_id: [NO_CLASS; sarex_ipc_types::MAX_PIXELS],
            confidence: [0; sarex_ipc_types::MAX_PIXELS],
        });
        for v in 10..20 {
            for u in 15..25 {
                let i = (v * w + u) as usize;
                depth.depth_mm[i] = 2000;
                seg.class_id[i] = 5;
                seg.confidence[i] = 204; // 0.8
            }
        }
        let params = Params {
            min_pixels: 1,
            stride: 1,
            max_depth_m: 6.0,
            min_confidence: 0.5,
        };
        let found = detect(&params, &depth, &seg).unwrap();
        assert_eq!(found.len(), 1);
        let d = found[0];
        assert_eq!((d.class_id, d.pixels), (5, 100));
        assert!((d.confidence - 0.8).abs() < 1e-6);
        // Pixel centres u + 0.5 in 15.5..24.5 are symmetric about cx = 20: right = 0 on
        // average; likewise down = 0 about cy = 15. So the centroid is 2 m straight ahead.
        let expected = [1.0, 3.0, 0.8];
        for (got, want) in d.position_m.iter().zip(expected) {
            assert!((f64::from(*got) - want).abs() < 1e-5, "{:?}", d.position_m);
        }
        // Fewer pixels than min_pixels: nothing.
        let strict = Params {
            min_pixels: 101,
            ..params
        };
        assert!(detect(&strict, &depth, &seg).unwrap().is_empty());
        // A class below the confidence floor: nothing.
        let confident = Params {
            min_confidence: 0.9,
            ..params
        };
        assert!(detect(&confident, &depth, &seg).unwrap().is_empty());
    }
}
