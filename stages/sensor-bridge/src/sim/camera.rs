//! The pinhole camera, its noise model, the output buffers, and the renderer.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sarex_ipc_types::{CameraIntrinsics, NO_CLASS};

use super::traverse::GridWalk;
use super::{Pose, SimWorld};

/// Confidence of a confused label relative to a correct one: a pixel given a wrong class has
/// confidence `CONFUSED_CONFIDENCE_FACTOR · confidence_mean` (± the jitter).
pub const CONFUSED_CONFIDENCE_FACTOR: f64 = 0.5;

/// Deepest depth (m) a `u16` millimetre value can hold.
const MAX_DEPTH_M: f64 = u16::MAX as f64 / 1000.0;

/// The simulated camera: image size, field of view, range, and mounting height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraSpec {
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Horizontal field of view (degrees), in (0, 180).
    pub fov_deg: f64,
    /// Deepest depth (m, along the optical axis) that returns a value; deeper is 0. At most
    /// 65.535 m (the largest `u16` millimetre value).
    pub max_range_m: f64,
    /// Height (m) of the optical centre above the floor.
    pub camera_height_m: f64,
}

impl Default for CameraSpec {
    /// 320 × 240 pixels, 60° horizontal field of view, 10 m range, 1 m above the floor.
    fn default() -> Self {
        CameraSpec {
            width: 320,
            height: 240,
            fov_deg: 60.0,
            max_range_m: 10.0,
            camera_height_m: 1.0,
        }
    }
}

impl CameraSpec {
    /// Focal length (pixels), the same along x and y (square pixels):
    /// `fx = fy = (width / 2) / tan(fov / 2)`.
    pub fn focal_length_px(&self) -> f64 {
        (self.width as f64 / 2.0) / (self.fov_deg.to_radians() / 2.0).tan()
    }

    /// The pinhole intrinsics: square pixels ([`CameraSpec::focal_length_px`]), principal
    /// point at the image centre (`cx = width / 2`, `cy = height / 2`, in the convention
    /// where pixel u spans [u, u + 1)).
    ///
    /// ```
    /// use sarex_sensor_bridge::sim::CameraSpec;
    /// let spec = CameraSpec { width: 320, height: 240, fov_deg: 90.0, ..CameraSpec::default() };
    /// let k = spec.intrinsics();
    /// assert_eq!((k.width, k.height), (320, 240));
    /// assert_eq!((k.fx, k.fy, k.cx, k.cy), (160.0, 160.0, 160.0, 120.0));
    /// ```
    pub fn intrinsics(&self) -> CameraIntrinsics {
        let f = self.focal_length_px() as f32;
        CameraIntrinsics {
            width: self.width as u32,
            height: self.height as u32,
            fx: f,
            fy: f,
            cx: self.width as f32 / 2.0,
            cy: self.height as f32 / 2.0,
        }
    }
}

/// Why [`Camera::new`] refused a [`CameraSpec`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// Width or height is 0, or larger than `u32` pixel counts allow.
    #[error("image of {width} x {height} pixels is empty or too large")]
    InvalidSize {
        /// Width (pixels).
        width: usize,
        /// Height (pixels).
        height: usize,
    },
    /// The field of view is not in (0, 180) degrees.
    #[error("horizontal field of view {fov_deg}° is not in (0, 180)")]
    InvalidFov {
        /// The value passed.
        fov_deg: f64,
    },
    /// The range is not in (0, 65.535] m.
    #[error("max range {max_range_m} m is not in (0, 65.535]")]
    InvalidMaxRange {
        /// The value passed.
        max_range_m: f64,
    },
    /// The camera height is not a finite positive number.
    #[error("camera height {camera_height_m} m is not a finite positive number")]
    InvalidCameraHeight {
        /// The value passed.
        camera_height_m: f64,
    },
}

/// Why [`SimWorld::render`] refused its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// An output slice has fewer than `width · height` entries.
    #[error("output `{buffer}` has {len} entries, the image needs {needed}")]
    FrameTooSmall {
        /// `"depth_mm"`, `"class_id"` or `"confidence"`.
        buffer: &'static str,
        /// Its length.
        len: usize,
        /// `width · height`.
        needed: usize,
    },
    /// A noise parameter is out of range.
    #[error("noise parameter `{field}` = {value} is out of range ({expected})")]
    InvalidNoise {
        /// The field's name.
        field: &'static str,
        /// The value passed.
        value: f64,
        /// The range it must be in.
        expected: &'static str,
    },
    /// The pose has a NaN or infinite coordinate.
    #[error("pose {pose:?} is not finite")]
    NonFinitePose {
        /// The pose passed.
        pose: Pose,
    },
}

/// The sensor's noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Depth noise, proportional: a hit at depth d reads d · (1 + depth_std_m · N(0, 1)), so the
    /// standard deviation is `depth_std_m` metres per metre of depth. At least 0.
    pub depth_std_m: f64,
    /// Probability, in [0, 1], that a labelled pixel gets a uniformly random other class.
    pub label_confusion: f64,
    /// Mean confidence, in [0, 1], of a correctly labelled pixel; a confused one has
    /// [`CONFUSED_CONFIDENCE_FACTOR`] times that.
    pub confidence_mean: f64,
    /// Half-width, in [0, 1], of the uniform jitter added to every labelled pixel's confidence
    /// (the result is clamped to [0, 1]).
    pub confidence_jitter: f64,
}

impl Noise {
    /// No noise: exact depths, correct labels, confidence 1.
    pub const NONE: Noise = Noise {
        depth_std_m: 0.0,
        label_confusion: 0.0,
        confidence_mean: 1.0,
        confidence_jitter: 0.0,
    };

    fn validate(&self) -> Result<(), RenderError> {
        let check = |field, value: f64, ok: bool, expected| {
            if ok {
                Ok(())
            } else {
                Err(RenderError::InvalidNoise {
                    field,
                    value,
                    expected,
                })
            }
        };
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        check(
            "depth_std_m",
            self.depth_std_m,
            self.depth_std_m >= 0.0 && self.depth_std_m.is_finite(),
            "finite, >= 0",
        )?;
        check(
            "label_confusion",
            self.label_confusion,
            unit(self.label_confusion),
            "[0, 1]",
        )?;
        check(
            "confidence_mean",
            self.confidence_mean,
            unit(self.confidence_mean),
            "[0, 1]",
        )?;
        check(
            "confidence_jitter",
            self.confidence_jitter,
            unit(self.confidence_jitter),
            "[0, 1]",
        )
    }
}

/// The caller's output buffers, row-major (index `v · width + u`, row 0 at the top), each at
/// least `width · height` long; only the first `width · height` entries are written. They can
/// be the arrays of a loaned shared-memory sample.
#[derive(Debug)]
pub struct FrameMut<'a> {
    /// Depth along the optical axis (mm), 0 where nothing is hit within the range.
    pub depth_mm: &'a mut [u16],
    /// Class id, [`NO_CLASS`] for floor, walls, furniture and no hit.
    pub class_id: &'a mut [u16],
    /// Confidence of the class id, 0–255 for 0–1; 0 exactly where the class is [`NO_CLASS`].
    pub confidence: &'a mut [u8],
}

/// An owned frame, for tests and offline use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Depth (mm), row-major.
    pub depth_mm: Vec<u16>,
    /// Class id, row-major.
    pub class_id: Vec<u16>,
    /// Confidence (0–255), row-major.
    pub confidence: Vec<u8>,
}

impl Frame {
    /// A zeroed frame of `width × height` pixels (class ids [`NO_CLASS`]).
    pub fn new(width: usize, height: usize) -> Frame {
        let n = width * height;
        Frame {
            width,
            height,
            depth_mm: vec![0; n],
            class_id: vec![NO_CLASS; n],
            confidence: vec![0; n],
        }
    }

    /// Borrows the buffers for [`SimWorld::render`].
    pub fn view_mut(&mut self) -> FrameMut<'_> {
        FrameMut {
            depth_mm: &mut self.depth_mm,
            class_id: &mut self.class_id,
            confidence: &mut self.confidence,
        }
    }

    /// Index of pixel (column `u`, row `v`).
    pub fn index(&self, u: usize, v: usize) -> usize {
        v * self.width + u
    }
}

/// An occupied cell crossed by a column's ray, in depth units (m along the optical axis).
#[derive(Debug, Clone, Copy)]
struct BlockCrossing {
    d_in: f64,
    d_out: f64,
    top_m: f64,
    label: u16,
}

/// An object whose footprint a column's ray passes through, over depths [d0, d1].
#[derive(Debug, Clone, Copy)]
struct ObjectSpan {
    object: u32,
    class: u16,
    d0: f64,
    d1: f64,
    z_min: f64,
    z_max: f64,
}

/// The ranges of one column's crossings and spans in the camera's scratch vectors.
#[derive(Debug, Clone, Copy, Default)]
struct Column {
    crossings: [u32; 2],
    spans: [u32; 2],
}

/// A validated [`CameraSpec`] with its per-row and per-column ray tables and the scratch
/// space the renderer reuses from frame to frame (so a frame allocates nothing once the
/// vectors have grown to the scene's size).
#[derive(Debug, Clone)]
pub struct Camera {
    spec: CameraSpec,
    /// Normalised x, (u + 0.5 − cx) / fx, per column.
    col_xn: Vec<f64>,
    /// Normalised y, (v + 0.5 − cy) / fy, per row (positive below the horizon).
    row_yn: Vec<f64>,
    columns: Vec<Column>,
    crossings: Vec<BlockCrossing>,
    spans: Vec<ObjectSpan>,
}

impl Camera {
    /// Validates the spec and precomputes the ray tables.
    ///
    /// # Errors
    /// [`CameraError`] for an empty image, a field of view outside (0, 180)°, a range outside
    /// (0, 65.535] m, or a camera height that is not positive.
    pub fn new(spec: CameraSpec) -> Result<Camera, CameraError> {
        let (w, h) = (spec.width, spec.height);
        if w == 0
            || h == 0
            || u32::try_from(w).is_err()
            || u32::try_from(h).is_err()
            || w.checked_mul(h).is_none()
        {
            return Err(CameraError::InvalidSize { width: w, height: h });
        }
        if !(spec.fov_deg > 0.0 && spec.fov_deg < 180.0) {
            return Err(CameraError::InvalidFov {
                fov_deg: spec.fov_deg,
            });
        }
        if !(spec.max_range_m > 0.0 && spec.max_range_m <= MAX_DEPTH_M) {
            return Err(CameraError::InvalidMaxRange {
                max_range_m: spec.max_range_m,
            });
        }
        if !(spec.camera_height_m > 0.0 && spec.camera_height_m.is_finite()) {
            return Err(CameraError::InvalidCameraHeight {
                camera_height_m: spec.camera_height_m,
            });
        }
        let f = spec.focal_length_px();
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        Ok(Camera {
            spec,
            col_xn: (0..w).map(|u| (u as f64 + 0.5 - cx) / f).collect(),
            row_yn: (0..h).map(|v| (v as f64 + 0.5 - cy) / f).collect(),
            columns: Vec::with_capacity(w),
            crossings: Vec::new(),
            spans: Vec::new(),
        })
    }

    /// The spec.
    pub fn spec(&self) -> &CameraSpec {
        &self.spec
    }

    /// The pinhole intrinsics ([`CameraSpec::intrinsics`]).
    pub fn intrinsics(&self) -> CameraIntrinsics {
        self.spec.intrinsics()
    }

    /// Pixels per frame, `width · height`.
    pub fn num_pixels(&self) -> usize {
        self.spec.width * self.spec.height
    }

    /// Pass 1: per column, walk the grid along the column's horizontal ray and collect the
    /// occupied cells and object footprints it crosses.
    fn cast_columns(&mut self, world: &SimWorld, pose: &Pose) {
        let (sin, cos) = pose.yaw_rad.sin_cos();
        let (forward, right) = ([cos, sin], [sin, -cos]);
        let origin = [pose.x_m, pose.y_m];
        let h = self.spec.camera_height_m;
        let max_d = self.spec.max_range_m;
        let yn_top = self.row_yn[0];
        self.columns.clear();
        self.crossings.clear();
        self.spans.clear();
        for &xn in &self.col_xn {
            let inv_l = 1.0 / (1.0 + xn * xn).sqrt();
            let dir = [
                (forward[0] + xn * right[0]) * inv_l,
                (forward[1] + xn * right[1]) * inv_l,
            ];
            let (c0, s0) = (self.crossings.len(), self.spans.len());
            let walk = GridWalk::new(world.width, world.height, world.resolution_m, origin, dir);
            for c in walk {
                let d_in = c.t_in * inv_l;
                // Beyond the range, or past the depth where even the top row met the floor.
                if d_in > max_d || (yn_top > 0.0 && h - yn_top * d_in <= 0.0) {
                    break;
                }
                for &i in world.objects_in(c.cell) {
                    if self.spans[s0..].iter().any(|s| s.object == i) {
                        continue;
                    }
                    let o = &world.objects[i as usize];
                    let (lo, hi) = (o.min(), o.max());
                    if let Some((t0, t1)) = slab_2d(origin, dir, [lo[0], lo[1]], [hi[0], hi[1]]) {
                        self.spans.push(ObjectSpan {
                            object: i,
                            class: o.class,
                            d0: t0.max(0.0) * inv_l,
                            d1: t1 * inv_l,
                            z_min: lo[2],
                            z_max: hi[2],
                        });
                    }
                }
                let top_m = world.block_height_m[c.cell];
                if top_m > 0.0 {
                    self.crossings.push(BlockCrossing {
                        d_in,
                        d_out: c.t_out * inv_l,
                        top_m,
                        label: world.block_label[c.cell],
                    });
                    if h - yn_top * d_in < top_m {
                        break; // even the top row meets this block's side: no ray goes on
                    }
                }
            }
            self.columns.push(Column {
                crossings: [c0 as u32, self.crossings.len() as u32],
                spans: [s0 as u32, self.spans.len() as u32],
            });
        }
    }
}

/// The interval [t0, t1] (t1 ≥ 0) of distances along the planar ray `origin + t · dir` inside
/// the rectangle [lo, hi] (the slab method, Kay & Kajiya 1986), or `None` if it misses or lies
/// behind the origin.
fn slab_2d(origin: [f64; 2], dir: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..2 {
        if dir[k] == 0.0 {
            if origin[k] < lo[k] || origin[k] > hi[k] {
                return None;
            }
        } else {
            let a = (lo[k] - origin[k]) / dir[k];
            let b = (hi[k] - origin[k]) / dir[k];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t0 <= t1 && t1 >= 0.0).then_some((t0, t1))
}

impl SimWorld {
    /// Renders one frame from `pose` into the caller's buffers: depth along the optical axis,
    /// class id and confidence per pixel (the algorithm is in the [module
    /// documentation](super)).
    ///
    /// # Arguments
    /// * `pose`: the robot's pose; the camera is `camera_height_m` above it, looking along the
    ///   yaw.
    /// * `camera`: the camera, with the scratch space the render reuses.
    /// * `noise`: depth noise (proportional Gaussian), label confusion and confidence.
    /// * `seed`: the frame's noise: image row v draws from its own stream (ChaCha8 seeded with
    ///   `seed`, stream v) in column order, so the frame is the same whatever the number of
    ///   threads rendering it. Nothing is drawn for a noise term that is zero.
    /// * `out`: the buffers, each at least `width · height` long.
    /// * `threads`: a pool whose every thread renders rows (each takes the next
    ///   `ROWS_PER_TASK` rows until none is left), or `None` for this thread alone.
    ///
    /// # Returns
    /// Per pixel: depth (mm, rounded, at least 1) of the nearest surface if it is within
    /// `max_range_m`, else 0; the class of the object hit, or [`NO_CLASS`] for floor, walls,
    /// furniture (unless [`SimWorld::with_furniture_labels`]) and no hit; the confidence,
    /// 0 exactly where the class is `NO_CLASS`, at least 1 elsewhere.
    ///
    /// # Errors
    /// [`RenderError`] for a short buffer, a noise parameter out of range, or a non-finite
    /// pose; nothing is written then.
    ///
    /// # Complexity
    /// O(columns · cells walked per column + pixels · (blocks before the hit + objects near the
    /// column)), the pixels spread over the pool's threads; no allocation once the camera's
    /// scratch has grown to the scene.
    pub fn render(
        &self,
        pose: &Pose,
        camera: &mut Camera,
        noise: &Noise,
        seed: u64,
        out: FrameMut<'_>,
        threads: Option<&rayon::ThreadPool>,
    ) -> Result<(), RenderError> {
        let n = camera.num_pixels();
        for (buffer, len) in [
            ("depth_mm", out.depth_mm.len()),
            ("class_id", out.class_id.len()),
            ("confidence", out.confidence.len()),
        ] {
            if len < n {
                return Err(RenderError::FrameTooSmall {
                    buffer,
                    len,
                    needed: n,
                });
            }
        }
        noise.validate()?;
        if !(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.yaw_rad.is_finite()) {
            return Err(RenderError::NonFinitePose { pose: *pose });
        }
        camera.cast_columns(self, pose);

        let camera = &*camera;
        let width = camera.spec.width;
        let (depth_mm, class_id, confidence) = (
            &mut out.depth_mm[..n],
            &mut out.class_id[..n],
            &mut out.confidence[..n],
        );
        let rows = ROWS_PER_TASK * width;
        let tasks = depth_mm
            .chunks_mut(rows)
            .zip(class_id.chunks_mut(rows))
            .zip(confidence.chunks_mut(rows))
            .enumerate();
        // (every thread of the pool is woken for the frame: `parallel::for_each`)
        sarex_core::parallel::for_each(threads, tasks, |(i, ((depth, class), conf))| {
            let lines = depth
                .chunks_mut(width)
                .zip(class.chunks_mut(width))
                .zip(conf.chunks_mut(width));
            for (v, ((depth, class), conf)) in (i * ROWS_PER_TASK..).zip(lines) {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(v as u64);
                self.render_row(camera, noise, v, &mut rng, RowMut { depth, class, conf });
            }
        });
        Ok(())
    }

    /// Image row `v` of [`SimWorld::render`], its noise from `rng`.
    fn render_row(&self, camera: &Camera, noise: &Noise, v: usize, rng: &mut ChaCha8Rng, out: RowMut<'_>) {
        let spec = camera.spec;
        let h = spec.camera_height_m;
        let num_classes = self.num_classes;
        let confuse = noise.label_confusion > 0.0 && num_classes > 1;
        let yn = camera.row_yn[v];
        let inv_yn = 1.0 / yn;
        let floor_d = if yn > 0.0 { h * inv_yn } else { f64::INFINITY };
        for (((column, depth), class), conf) in camera
            .columns
            .iter()
            .zip(out.depth.iter_mut())
            .zip(out.class.iter_mut())
            .zip(out.conf.iter_mut())
        {
            let mut best = floor_d;
            let mut label = NO_CLASS;
            let [c0, c1] = column.crossings;
            for c in &camera.crossings[c0 as usize..c1 as usize] {
                if c.d_in >= best {
                    break;
                }
                if h - yn * c.d_in < c.top_m {
                    (best, label) = (c.d_in, c.label); // the block's side
                    break;
                }
                if yn > 0.0 && h - yn * c.d_out < c.top_m {
                    (best, label) = ((h - c.top_m) * inv_yn, c.label); // its top
                    break;
                }
            }
            let [s0, s1] = column.spans;
            for o in &camera.spans[s0 as usize..s1 as usize] {
                if o.d0 >= best {
                    continue;
                }
                // Depths at which the ray's height h − yn · d is within [z_min, z_max].
                let (lo, hi) = if yn > 0.0 {
                    ((h - o.z_max) * inv_yn, (h - o.z_min) * inv_yn)
                } else if yn < 0.0 {
                    ((h - o.z_min) * inv_yn, (h - o.z_max) * inv_yn)
                } else if (o.z_min..=o.z_max).contains(&h) {
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    continue;
                };
                let (enter, exit) = (lo.max(o.d0), hi.min(o.d1));
                if enter <= exit && exit >= 0.0 && enter < best {
                    (best, label) = (enter.max(0.0), o.class);
                }
            }
            if best > spec.max_range_m {
                (*depth, *class, *conf) = (0, NO_CLASS, 0);
                continue;
            }
            let d = if noise.depth_std_m > 0.0 {
                let z: f64 = StandardNormal.sample(rng);
                best * (1.0 + noise.depth_std_m * z)
            } else {
                best
            };
            *depth = round_in_range((d * 1000.0).clamp(1.0, f64::from(u16::MAX))) as u16;
            if label == NO_CLASS {
                (*class, *conf) = (NO_CLASS, 0);
                continue;
            }
            let mut c = noise.confidence_mean;
            if confuse && rng.random::<f64>() < noise.label_confusion {
                let other = rng.random_range(0..num_classes - 1) as u16;
                label = if other >= label { other + 1 } else { other };
                c *= CONFUSED_CONFIDENCE_FACTOR;
            }
            if noise.confidence_jitter > 0.0 {
                c += noise.confidence_jitter * (2.0 * rng.random::<f64>() - 1.0);
            }
            *class = label;
            *conf = round_in_range(c.clamp(0.0, 1.0) * 255.0).max(1.0) as u8;
        }
    }
}

/// `x.round()` (half away from zero) for 0 ≤ x < 2⁵², without the call to libm's `round`
/// that `f64::round` makes on x86-64's baseline instruction set (a tenth of the render's time
/// at two per pixel): the integer part by conversion, exact in that range, and the fraction
/// `x − t`, exact too. (Through `i64`, which the range fits: a conversion to and from `u64`
/// is a branch and five instructions each way on that instruction set, one each for `i64`.)
pub(super) fn round_in_range(x: f64) -> f64 {
    let t = x as i64 as f64;
    if x - t >= 0.5 { t + 1.0 } else { t }
}

/// Image rows a render thread takes at a time (a row is a few microseconds).
pub const ROWS_PER_TASK: usize = 8;

/// One image row of the three output buffers.
struct RowMut<'a> {
    depth: &'a mut [u16],
    class: &'a mut [u16],
    conf: &'a mut [u8],
}
