//! ROS 2 messages into SAREx payloads (a bag replayed as the sensor bridge's frames), and
//! SAREx payloads into ROS 2 messages (a recording exported as a bag).
//!
//! Conventions, ROS's and SAREx's alike: images row-major from the top-left; depth `16UC1` in
//! millimetres (0: no return) or `32FC1` in metres (NaN, ±∞ or ≤ 0: no return); an occupancy
//! grid row-major from its origin corner (row 0 at the origin's y, as SAREx's row 0), cells
//! −1 unknown and 0–100 occupancy, read as `nav2_map_server` thresholds them (occupied from
//! 65, free up to 19, unknown between); poses planar (x, y and the heading about +z).

use sarex_ipc_types::{
    CELL_FREE, CELL_OCCUPIED, CELL_UNKNOWN, CameraIntrinsics, DepthFrame, MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH,
    MAX_MAP_SIDE, NO_CLASS, OccupancyMap, SegmentationFrame,
};

use crate::msgs::{CameraInfo, Header, Image, MapMetaData, OccupancyGrid, Point, Pose, Quaternion, Time};

/// Grid values from this up are occupied (`nav2_map_server`'s `occupied_thresh` 0.65).
pub const OCCUPIED_FROM: i8 = 65;
/// Grid values up to this are free (its `free_thresh` 0.196).
pub const FREE_UP_TO: i8 = 19;

/// Why a message cannot become a SAREx payload.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// An image encoding this input does not take.
    #[error("encoding `{encoding}` is not one of {accepted}")]
    Encoding {
        /// The message's encoding.
        encoding: String,
        /// What the input takes.
        accepted: &'static str,
    },
    /// The data does not hold what the width, height and step declare.
    #[error(
        "declares {width}×{height} pixels of {bytes_per_pixel} B with a step of {step} B ({need} B) but carries {have} B"
    )]
    Size {
        /// Declared columns.
        width: u32,
        /// Declared rows.
        height: u32,
        /// Bytes per pixel of the encoding.
        bytes_per_pixel: u32,
        /// Declared bytes per row.
        step: u32,
        /// Bytes the declaration needs.
        need: u64,
        /// Bytes the message carries.
        have: usize,
    },
    /// Larger than a SAREx payload holds.
    #[error("{what} of {width}×{height} is larger than SAREx takes ({max_width}×{max_height})")]
    TooLarge {
        /// An image or a map.
        what: &'static str,
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Most columns.
        max_width: usize,
        /// Most rows.
        max_height: usize,
    },
    /// Two messages of one frame that do not fit together.
    #[error("{0}")]
    Mismatch(String),
    /// A value that cannot be used.
    #[error("{0}")]
    Invalid(String),
}

/// Whether `what` of `width` × `height` is non-empty and within `(max width, max height)`.
fn fits(
    what: &'static str,
    width: u32,
    height: u32,
    (max_width, max_height): (usize, usize),
) -> Result<(), ConvertError> {
    if width == 0 || height == 0 || width as usize > max_width || height as usize > max_height {
        return Err(ConvertError::TooLarge {
            what,
            width,
            height,
            max_width,
            max_height,
        });
    }
    Ok(())
}

/// Bytes per pixel of `image`'s encoding if it is one of `accepted` (`(encoding, bytes)`).
fn checked_layout(image: &Image, accepted: &[(&str, u32)], names: &'static str) -> Result<u32, ConvertError> {
    let Some(&(_, bytes_per_pixel)) = accepted.iter().find(|(e, _)| *e == image.encoding) else {
        return Err(ConvertError::Encoding {
            encoding: image.encoding.clone(),
            accepted: names,
        });
    };
    fits(
        "an image",
        image.width,
        image.height,
        (MAX_IMAGE_WIDTH, MAX_IMAGE_HEIGHT),
    )?;
    let need = u64::from(image.step) * u64::from(image.height);
    if u64::from(image.step) < u64::from(image.width) * u64::from(bytes_per_pixel)
        || (image.data.len() as u64) < need
    {
        return Err(ConvertError::Size {
            width: image.width,
            height: image.height,
            bytes_per_pixel,
            step: image.step,
            need: need.max(u64::from(image.width) * u64::from(image.height) * u64::from(bytes_per_pixel)),
            have: image.data.len(),
        });
    }
    Ok(bytes_per_pixel)
}

/// Pixel `(row, col)`'s bytes.
fn pixel(image: &Image, bytes_per_pixel: u32, row: u32, col: u32) -> &[u8] {
    let at = (row * image.step + col * bytes_per_pixel) as usize;
    &image.data[at..at + bytes_per_pixel as usize]
}

fn u16_of(bytes: &[u8], big_endian: bool) -> u16 {
    let b = [bytes[0], bytes[1]];
    if big_endian {
        u16::from_be_bytes(b)
    } else {
        u16::from_le_bytes(b)
    }
}

/// Where ROS and SAREx put a pixel: ROS (as OpenCV) has pixel u's centre at u, SAREx has
/// pixel u span [u, u + 1), its centre at u + 0.5; so SAREx's principal point is ROS's + 0.5.
pub const PIXEL_CENTRE: f64 = 0.5;

/// The pinhole intrinsics of a camera info (`k`: fx at 0, cx at 2, fy at 4, cy at 5), the
/// principal point moved to SAREx's pixel convention ([`PIXEL_CENTRE`]).
pub fn intrinsics(info: &CameraInfo) -> Result<CameraIntrinsics, ConvertError> {
    let (fx, fy, cx, cy) = (
        info.k[0],
        info.k[4],
        info.k[2] + PIXEL_CENTRE,
        info.k[5] + PIXEL_CENTRE,
    );
    if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(ConvertError::Invalid(format!(
            "camera info: no pinhole intrinsics in k (fx {fx}, fy {fy}, cx {cx}, cy {cy})"
        )));
    }
    Ok(CameraIntrinsics {
        width: info.width,
        height: info.height,
        fx: fx as f32,
        fy: fy as f32,
        cx: cx as f32,
        cy: cy as f32,
    })
}

/// A depth image (`16UC1` mm or `32FC1` m) into `out.depth_mm`, with `intrinsics` (whose size
/// must be the image's); `out.pose` is left to the caller.
pub fn depth(image: &Image, intrinsics: &CameraIntrinsics, out: &mut DepthFrame) -> Result<(), ConvertError> {
    let bpp = checked_layout(
        image,
        &[("16UC1", 2), ("mono16", 2), ("32FC1", 4)],
        "16UC1 (mm), mono16 (mm), 32FC1 (m)",
    )?;
    if (intrinsics.width, intrinsics.height) != (image.width, image.height) {
        return Err(ConvertError::Mismatch(format!(
            "the depth image is {}×{} but its camera info says {}×{}",
            image.width, image.height, intrinsics.width, intrinsics.height
        )));
    }
    let big = image.is_bigendian != 0;
    out.intrinsics = *intrinsics;
    for row in 0..image.height {
        for col in 0..image.width {
            let p = pixel(image, bpp, row, col);
            let mm = match bpp {
                2 => u16_of(p, big),
                _ => {
                    let b = [p[0], p[1], p[2], p[3]];
                    let m = if big {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    if m.is_finite() && m > 0.0 {
                        // (rounded to the millimetre; beyond 65.534 m is no return)
                        let mm = (f64::from(m) * 1e3).round();
                        if mm < f64::from(u16::MAX) { mm as u16 } else { 0 }
                    } else {
                        0
                    }
                }
            };
            out.depth_mm[(row * image.width + col) as usize] = mm;
        }
    }
    Ok(())
}

/// A table from a labeller's class ids (a bag's segmentation image values) to SAREx class ids
/// (the index of the class name in the model): ids not in it are background.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Labels {
    /// `sarex_id[bag id]`, [`NO_CLASS`] where the bag id names no class SAREx knows.
    pub sarex_id: Vec<u16>,
    /// Classes of the SAREx side (`num_classes` of the frames).
    pub num_classes: u32,
}

impl Labels {
    /// The table from `bag_names` (bag id → class name) to the indices of `classes`; a name
    /// `classes` does not hold maps to background, and is returned in the second list.
    pub fn new(
        bag_names: &[(u32, String)],
        classes: &[String],
    ) -> Result<(Labels, Vec<String>), ConvertError> {
        let most = bag_names.iter().map(|(id, _)| *id).max().unwrap_or(0);
        if most > u32::from(u16::MAX) - 1 {
            return Err(ConvertError::Invalid(format!(
                "labels: class id {most} is beyond mono16"
            )));
        }
        let mut sarex_id = vec![NO_CLASS; most as usize + 1];
        let mut unknown = Vec::new();
        for (id, name) in bag_names {
            match classes.iter().position(|c| c == name) {
                Some(i) => sarex_id[*id as usize] = i as u16,
                None => unknown.push(name.clone()),
            }
        }
        Ok((
            Labels {
                sarex_id,
                num_classes: classes.len() as u32,
            },
            unknown,
        ))
    }

    /// The identity on `num_classes` ids (a bag that uses SAREx's class ids).
    pub fn identity(num_classes: u32) -> Labels {
        Labels {
            sarex_id: (0..num_classes.min(u32::from(u16::MAX)) as u16).collect(),
            num_classes,
        }
    }

    fn map(&self, id: u16) -> u16 {
        self.sarex_id.get(usize::from(id)).copied().unwrap_or(NO_CLASS)
    }
}

/// A segmentation image (`mono8`/`mono16`, or `8UC1`/`16UC1`: class ids) into `out`, through
/// `labels`; the confidence from a `mono8` image of the same size, or 255 everywhere.
pub fn segmentation(
    image: &Image,
    confidence: Option<&Image>,
    labels: &Labels,
    out: &mut SegmentationFrame,
) -> Result<(), ConvertError> {
    let bpp = checked_layout(
        image,
        &[("mono8", 1), ("8UC1", 1), ("mono16", 2), ("16UC1", 2)],
        "mono8, 8UC1, mono16, 16UC1 (class ids)",
    )?;
    let confidence_bpp = match confidence {
        Some(c) => {
            let bpp = checked_layout(c, &[("mono8", 1), ("8UC1", 1)], "mono8, 8UC1 (0–255)")?;
            if (c.width, c.height) != (image.width, image.height) {
                return Err(ConvertError::Mismatch(format!(
                    "the confidence image is {}×{} but the segmentation {}×{}",
                    c.width, c.height, image.width, image.height
                )));
            }
            Some(bpp)
        }
        None => None,
    };
    let big = image.is_bigendian != 0;
    out.width = image.width;
    out.height = image.height;
    out.num_classes = labels.num_classes;
    for row in 0..image.height {
        for col in 0..image.width {
            let p = pixel(image, bpp, row, col);
            let id = if bpp == 1 { u16::from(p[0]) } else { u16_of(p, big) };
            let i = (row * image.width + col) as usize;
            out.class_id[i] = if id == NO_CLASS { NO_CLASS } else { labels.map(id) };
            out.confidence[i] = match (confidence, confidence_bpp) {
                (Some(c), Some(cb)) => pixel(c, cb, row, col)[0],
                _ => u8::MAX,
            };
        }
    }
    Ok(())
}

/// An occupancy grid into `out` (its origin must not be rotated: SAREx maps are axis-aligned).
pub fn map(grid: &OccupancyGrid, out: &mut OccupancyMap) -> Result<(), ConvertError> {
    let info = &grid.info;
    fits("a map", info.width, info.height, (MAX_MAP_SIDE, MAX_MAP_SIDE))?;
    let cells = info.width as usize * info.height as usize;
    if grid.data.len() != cells {
        return Err(ConvertError::Size {
            width: info.width,
            height: info.height,
            bytes_per_pixel: 1,
            step: info.width,
            need: cells as u64,
            have: grid.data.len(),
        });
    }
    let yaw = info.origin.orientation.yaw();
    if yaw.abs() > 1e-6 {
        return Err(ConvertError::Invalid(format!(
            "map: the origin is rotated by {yaw:.4} rad; SAREx takes axis-aligned maps only"
        )));
    }
    if !info.resolution.is_finite() || info.resolution <= 0.0 {
        return Err(ConvertError::Invalid(format!(
            "map: resolution {} m",
            info.resolution
        )));
    }
    out.width = info.width;
    out.height = info.height;
    out.resolution_m = info.resolution;
    out.origin_x_m = info.origin.position.x as f32;
    out.origin_y_m = info.origin.position.y as f32;
    for (cell, &v) in out.cells[..cells].iter_mut().zip(&grid.data) {
        *cell = match v {
            v if v >= OCCUPIED_FROM => CELL_OCCUPIED,
            v if (0..=FREE_UP_TO).contains(&v) => CELL_FREE,
            _ => CELL_UNKNOWN,
        };
    }
    Ok(())
}

/// A SAREx map as an occupancy grid in frame `frame_id` at `stamp` (free 0, occupied 100,
/// unknown −1).
pub fn grid_of(map: &OccupancyMap, frame_id: &str, stamp: Time) -> OccupancyGrid {
    let cells = map.width as usize * map.height as usize;
    OccupancyGrid {
        header: Header {
            stamp,
            frame_id: frame_id.to_owned(),
        },
        info: MapMetaData {
            map_load_time: stamp,
            resolution: map.resolution_m,
            width: map.width,
            height: map.height,
            origin: Pose {
                position: Point {
                    x: f64::from(map.origin_x_m),
                    y: f64::from(map.origin_y_m),
                    z: 0.0,
                },
                orientation: Quaternion::default(),
            },
        },
        data: map.cells[..cells]
            .iter()
            .map(|&c| match c {
                CELL_FREE => 0,
                CELL_OCCUPIED => 100,
                _ => -1,
            })
            .collect(),
    }
}

/// A SAREx depth frame as a `16UC1` image and its camera info.
pub fn depth_image_of(frame: &DepthFrame, frame_id: &str, stamp: Time) -> (Image, CameraInfo) {
    let k = &frame.intrinsics;
    let pixels = (k.width * k.height) as usize;
    let header = Header {
        stamp,
        frame_id: frame_id.to_owned(),
    };
    let image = Image {
        header: header.clone(),
        height: k.height,
        width: k.width,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: k.width * 2,
        data: frame.depth_mm[..pixels]
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect(),
    };
    let (fx, fy) = (f64::from(k.fx), f64::from(k.fy));
    let (cx, cy) = (f64::from(k.cx) - PIXEL_CENTRE, f64::from(k.cy) - PIXEL_CENTRE);
    let info = CameraInfo {
        header,
        height: k.height,
        width: k.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    };
    (image, info)
}

/// A SAREx segmentation frame as a `mono16` class-id image and a `mono8` confidence image.
pub fn segmentation_images_of(frame: &SegmentationFrame, frame_id: &str, stamp: Time) -> (Image, Image) {
    let pixels = (frame.width * frame.height) as usize;
    let header = Header {
        stamp,
        frame_id: frame_id.to_owned(),
    };
    let image = |encoding: &str, bpp: u32, data: Vec<u8>| Image {
        header: header.clone(),
        height: frame.height,
        width: frame.width,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: frame.width * bpp,
        data,
    };
    (
        image(
            "mono16",
            2,
            frame.class_id[..pixels]
                .iter()
                .flat_map(|c| c.to_le_bytes())
                .collect(),
        ),
        image("mono8", 1, frame.confidence[..pixels].to_vec()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarex_ipc_types::boxed_default;

    fn image(encoding: &str, width: u32, height: u32, bpp: u32, data: Vec<u8>) -> Image {
        Image {
            encoding: encoding.into(),
            width,
            height,
            step: width * bpp,
            data,
            ..Image::default()
        }
    }

    fn intrinsics_of(width: u32, height: u32) -> CameraIntrinsics {
        CameraIntrinsics {
            width,
            height,
            fx: 100.0,
            fy: 100.0,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
        }
    }

    #[test]
    fn depth_in_millimetres_and_in_metres() {
        let mut out = boxed_default::<DepthFrame>();
        let mm = image(
            "16UC1",
            2,
            1,
            2,
            [1234u16, 0].iter().flat_map(|v| v.to_le_bytes()).collect(),
        );
        depth(&mm, &intrinsics_of(2, 1), &mut out).unwrap();
        assert_eq!(out.depth_mm[..2], [1234, 0]);
        let mut be = mm.clone();
        be.is_bigendian = 1;
        be.data = [1234u16, 7].iter().flat_map(|v| v.to_be_bytes()).collect();
        depth(&be, &intrinsics_of(2, 1), &mut out).unwrap();
        assert_eq!(out.depth_mm[..2], [1234, 7]);
        let metres = [1.2345f32, f32::NAN, -1.0, 0.0, f32::INFINITY, 70.0];
        let m = image(
            "32FC1",
            6,
            1,
            4,
            metres.iter().flat_map(|v| v.to_le_bytes()).collect(),
        );
        depth(&m, &intrinsics_of(6, 1), &mut out).unwrap();
        assert_eq!(out.depth_mm[..6], [1235, 0, 0, 0, 0, 0]);
        assert_eq!(out.intrinsics, intrinsics_of(6, 1));
    }

    #[test]
    fn an_image_that_does_not_hold_its_declared_size_is_refused() {
        let mut out = boxed_default::<DepthFrame>();
        let short = image("16UC1", 640, 480, 2, vec![0; 30]);
        let e = depth(&short, &intrinsics_of(640, 480), &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                ConvertError::Size {
                    have: 30,
                    need: 614_400,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("640×480"), "{e}");
        let mut narrow_step = image("16UC1", 4, 2, 2, vec![0; 16]);
        narrow_step.step = 6;
        assert!(matches!(
            depth(&narrow_step, &intrinsics_of(4, 2), &mut out),
            Err(ConvertError::Size { .. })
        ));
        let huge = image("16UC1", 4000, 3000, 2, vec![]);
        assert!(matches!(
            depth(&huge, &intrinsics_of(4000, 3000), &mut out),
            Err(ConvertError::TooLarge { .. })
        ));
        let colour = image("bgr8", 2, 1, 3, vec![0; 6]);
        let e = depth(&colour, &intrinsics_of(2, 1), &mut out).unwrap_err();
        assert!(e.to_string().contains("`bgr8`"), "{e}");
        assert!(matches!(
            depth(
                &image("16UC1", 2, 1, 2, vec![0; 4]),
                &intrinsics_of(3, 1),
                &mut out
            ),
            Err(ConvertError::Mismatch(_))
        ));
    }

    /// Rows padded past their pixels (a step larger than width · bytes) are read by the step.
    #[test]
    fn padded_rows_are_read_by_their_step() {
        let mut out = boxed_default::<SegmentationFrame>();
        let mut padded = image("mono8", 2, 2, 1, vec![1, 2, 99, 3, 4, 99]);
        padded.step = 3;
        segmentation(&padded, None, &Labels::identity(8), &mut out).unwrap();
        assert_eq!(out.class_id[..4], [1, 2, 3, 4]);
        assert_eq!(out.confidence[..4], [255; 4]);
    }

    #[test]
    fn class_ids_go_through_the_labels() {
        let classes: Vec<String> = ["cup", "table", "kettle"].map(String::from).to_vec();
        let (labels, unknown) = Labels::new(
            &[(3, "kettle".into()), (5, "cup".into()), (6, "sofa".into())],
            &classes,
        )
        .unwrap();
        assert_eq!(unknown, ["sofa"]);
        let ids = [3u16, 5, 6, 9, NO_CLASS];
        let seg = image(
            "mono16",
            5,
            1,
            2,
            ids.iter().flat_map(|v| v.to_le_bytes()).collect(),
        );
        let conf = image("mono8", 5, 1, 1, vec![10, 20, 30, 40, 50]);
        let mut out = boxed_default::<SegmentationFrame>();
        segmentation(&seg, Some(&conf), &labels, &mut out).unwrap();
        assert_eq!(out.class_id[..5], [2, 0, NO_CLASS, NO_CLASS, NO_CLASS]);
        assert_eq!(out.confidence[..5], [10, 20, 30, 40, 50]);
        assert_eq!(out.num_classes, 3);
        let wrong = image("mono8", 4, 1, 1, vec![0; 4]);
        assert!(matches!(
            segmentation(&seg, Some(&wrong), &labels, &mut out),
            Err(ConvertError::Mismatch(_))
        ));
    }

    #[test]
    fn a_grid_is_thresholded_as_the_map_server_does_and_comes_back() {
        let mut grid = OccupancyGrid::default();
        grid.info.width = 3;
        grid.info.height = 2;
        grid.info.resolution = 0.125;
        grid.info.origin.position.x = -1.5;
        grid.info.origin.position.y = 2.0;
        grid.data = vec![0, 19, 20, 64, 65, -1];
        let mut out = boxed_default::<OccupancyMap>();
        map(&grid, &mut out).unwrap();
        assert_eq!(
            out.cells[..6],
            [
                CELL_FREE,
                CELL_FREE,
                CELL_UNKNOWN,
                CELL_UNKNOWN,
                CELL_OCCUPIED,
                CELL_UNKNOWN
            ]
        );
        assert_eq!(
            (
                out.width,
                out.height,
                out.resolution_m,
                out.origin_x_m,
                out.origin_y_m
            ),
            (3, 2, 0.125, -1.5, 2.0)
        );
        let back = grid_of(&out, "map", Time::default());
        assert_eq!(back.data, [0, 0, -1, -1, 100, -1]);
        assert_eq!(back.info.origin.position.x, -1.5);
        grid.data.pop();
        assert!(matches!(map(&grid, &mut out), Err(ConvertError::Size { .. })));
        grid.data.push(0);
        grid.info.origin.orientation = Quaternion::from_yaw(0.5);
        assert!(matches!(map(&grid, &mut out), Err(ConvertError::Invalid(_))));
    }

    /// SAREx frames exported as images and read back are the same frames.
    #[test]
    fn frames_survive_the_way_out_and_back() {
        let mut d = boxed_default::<DepthFrame>();
        d.intrinsics = intrinsics_of(3, 2);
        d.depth_mm[..6].copy_from_slice(&[0, 1, 2, 65_000, 4, 5]);
        let (image, info) = depth_image_of(&d, "cam", Time::default());
        let mut back = boxed_default::<DepthFrame>();
        depth(&image, &intrinsics(&info).unwrap(), &mut back).unwrap();
        assert_eq!(back.depth_mm[..6], d.depth_mm[..6]);
        assert_eq!(back.intrinsics, d.intrinsics);
        let mut s = boxed_default::<SegmentationFrame>();
        (s.width, s.height, s.num_classes) = (3, 2, 4);
        s.class_id[..6].copy_from_slice(&[0, 1, NO_CLASS, 3, 2, 1]);
        s.confidence[..6].copy_from_slice(&[9, 8, 7, 6, 5, 4]);
        let (ids, conf) = segmentation_images_of(&s, "cam", Time::default());
        let mut sb = boxed_default::<SegmentationFrame>();
        segmentation(&ids, Some(&conf), &Labels::identity(4), &mut sb).unwrap();
        assert_eq!(sb.class_id[..6], s.class_id[..6]);
        assert_eq!(sb.confidence[..6], s.confidence[..6]);
    }
}
