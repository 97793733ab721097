//! Tests of the simulator against independent computations: closed forms for walls, floor,
//! furniture and objects, a brute-force ray marcher, and the motion model's probabilities.

use std::f64::consts::{FRAC_PI_2, PI};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_core::generate::vocabulary::Vocabulary;
use sarex_core::generate::world::{Furniture, PlacedObject, World};
use sarex_core::mdp::Action;
use sarex_ipc_types::NO_CLASS;

use super::traverse::GridWalk;
use super::*;

/// An empty room: a one-cell wall around a `width × height` grid, nothing inside.
fn room(width: usize, height: usize, resolution_m: f64) -> World {
    let mut occupied = vec![false; width * height];
    for row in 0..height {
        for col in 0..width {
            if row == 0 || col == 0 || row + 1 == height || col + 1 == width {
                occupied[row * width + col] = true;
            }
        }
    }
    World {
        width,
        height,
        resolution_m,
        occupied,
        furniture: Vec::new(),
        objects: Vec::new(),
    }
}

fn sim(world: &World) -> SimWorld {
    SimWorld::new(world, &Vocabulary::household()).unwrap()
}

fn spec() -> CameraSpec {
    CameraSpec {
        width: 320,
        height: 240,
        fov_deg: 60.0,
        max_range_m: 10.0,
        camera_height_m: 1.0,
    }
}

fn render(world: &SimWorld, pose: &Pose, spec: CameraSpec, noise: &Noise, seed: u64) -> Frame {
    let mut camera = Camera::new(spec).unwrap();
    let mut frame = Frame::new(spec.width, spec.height);
    world
        .render(pose, &mut camera, noise, seed, frame.view_mut(), None)
        .unwrap();
    frame
}

/// Normalised image coordinates of pixel (u, v)'s centre, from the pinhole model written out
/// here: f = (W / 2) / tan(fov / 2), principal point at the image centre.
fn normalised(spec: &CameraSpec, u: usize, v: usize) -> (f64, f64) {
    let f = (spec.width as f64 / 2.0) / (spec.fov_deg.to_radians() / 2.0).tan();
    (
        (u as f64 + 0.5 - spec.width as f64 / 2.0) / f,
        (v as f64 + 0.5 - spec.height as f64 / 2.0) / f,
    )
}

/// Floor depth of a pixel by trigonometry: the ray's angle below the horizon α has
/// tan α = y_n / sqrt(1 + x_n²) and its azimuth from the axis β has tan β = x_n; it meets the
/// floor at horizontal distance h / tan α, whose projection on the optical axis is
/// (h / tan α) · cos β.
fn floor_depth(h: f64, xn: f64, yn: f64) -> f64 {
    let alpha = yn.atan2((1.0 + xn * xn).sqrt());
    let beta = xn.atan();
    h / alpha.tan() * beta.cos()
}

/// The perpendicular distance from (x, y) to the inner face of the outer wall in front, for a
/// robot facing one of the four grid directions in `room(w, h, res)`.
fn wall_distance(world: &World, x: f64, y: f64, action: Action) -> f64 {
    let res = world.resolution_m;
    match action {
        Action::Right => (world.width - 1) as f64 * res - x,
        Action::Left => x - res,
        Action::Backward => (world.height - 1) as f64 * res - y,
        Action::Forward => y - res,
    }
}

#[test]
fn wall_pixels_have_the_perpendicular_distance_as_depth() {
    let world = room(32, 32, 0.25);
    let s = sim(&world);
    let spec = spec();
    let (x, y) = (13.5 * 0.25, 17.5 * 0.25);
    for action in Action::ALL {
        let pose = Pose {
            x_m: x,
            y_m: y,
            yaw_rad: SimWorld::yaw_of(action),
        };
        let frame = render(&s, &pose, spec, &Noise::NONE, 0);
        let d = wall_distance(&world, x, y, action);
        let mut wall = 0;
        for v in 0..spec.height {
            for u in 0..spec.width {
                let (xn, yn) = normalised(&spec, u, v);
                let z = spec.camera_height_m - yn * d; // height where the ray meets the wall plane
                if z > 1e-6 && z < WALL_HEIGHT_M - 1e-6 {
                    let i = frame.index(u, v);
                    let mm = f64::from(frame.depth_mm[i]);
                    assert!(
                        (mm - d * 1000.0).abs() <= 1.0,
                        "{action:?} pixel ({u}, {v}): {mm} mm, wall at {d} m (x_n {xn})"
                    );
                    assert_eq!((frame.class_id[i], frame.confidence[i]), (NO_CLASS, 0));
                    wall += 1;
                }
            }
        }
        assert!(wall > spec.width * 50, "{action:?}: {wall} wall pixels");
    }
}

#[test]
fn floor_pixels_match_the_trigonometric_closed_form_and_sky_is_empty() {
    let world = room(32, 32, 0.25);
    let s = sim(&world);
    let mut sky = 0;
    for spec in [
        spec(),
        CameraSpec {
            width: 161,
            height: 121,
            fov_deg: 75.0,
            camera_height_m: 0.6,
            ..spec()
        },
    ] {
        let (x, y) = (13.5 * 0.25, 17.5 * 0.25);
        for action in Action::ALL {
            let pose = Pose {
                x_m: x,
                y_m: y,
                yaw_rad: SimWorld::yaw_of(action),
            };
            let frame = render(&s, &pose, spec, &Noise::NONE, 0);
            let d = wall_distance(&world, x, y, action);
            let mut floor = 0;
            for v in 0..spec.height {
                for u in 0..spec.width {
                    let (xn, yn) = normalised(&spec, u, v);
                    let z = spec.camera_height_m - yn * d;
                    let i = frame.index(u, v);
                    if z < -1e-6 {
                        let expected = floor_depth(spec.camera_height_m, xn, yn);
                        let mm = f64::from(frame.depth_mm[i]);
                        assert!(
                            (mm - expected * 1000.0).abs() <= 1.0,
                            "{action:?} pixel ({u}, {v}): {mm} mm, floor at {expected} m"
                        );
                        assert_eq!(frame.class_id[i], NO_CLASS);
                        floor += 1;
                    } else if z > WALL_HEIGHT_M + 1e-6 {
                        // Over the wall and off the map: nothing to hit.
                        assert_eq!(frame.depth_mm[i], 0, "{action:?} pixel ({u}, {v})");
                        sky += 1;
                    }
                }
            }
            assert!(floor > spec.width * 10, "{action:?}: {floor} floor pixels");
        }
    }
    assert!(sky > 0);
}

#[test]
fn depth_beyond_the_range_is_zero() {
    let world = room(32, 32, 0.25);
    let s = sim(&world);
    let spec = CameraSpec {
        max_range_m: 3.0,
        ..spec()
    };
    // Facing +x from x = 3.375: the wall is 4.375 m away, beyond the range.
    let pose = Pose {
        x_m: 3.375,
        y_m: 4.375,
        yaw_rad: 0.0,
    };
    let frame = render(&s, &pose, spec, &Noise::NONE, 0);
    for v in 0..spec.height {
        for u in 0..spec.width {
            let (xn, yn) = normalised(&spec, u, v);
            let i = frame.index(u, v);
            let floor = if yn > 0.0 {
                floor_depth(spec.camera_height_m, xn, yn)
            } else {
                f64::INFINITY
            };
            if floor < 3.0 - 1e-6 {
                assert!((f64::from(frame.depth_mm[i]) - floor * 1000.0).abs() <= 1.0);
            } else if floor > 3.0 + 1e-6 {
                assert_eq!(frame.depth_mm[i], 0, "pixel ({u}, {v})");
            }
        }
    }
}

/// Entry distance of the ray `o + t·dir` into the box [lo, hi] (the slab method written out
/// in 3-D), if it hits it in front of the origin.
fn ray_box(o: [f64; 3], dir: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if dir[k].abs() < 1e-15 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo[k] - o[k]) / dir[k], (hi[k] - o[k]) / dir[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

/// Camera-frame ray of pixel (u, v) in the map frame, scaled so its optical-axis component is
/// 1 (a distance along it is a depth), and the camera centre.
fn pixel_ray(spec: &CameraSpec, pose: &Pose, u: usize, v: usize) -> ([f64; 3], [f64; 3]) {
    let (xn, yn) = normalised(spec, u, v);
    let (sin, cos) = pose.yaw_rad.sin_cos();
    let dir = [cos + xn * sin, sin - xn * cos, -yn];
    ([pose.x_m, pose.y_m, spec.camera_height_m], dir)
}

#[test]
fn furniture_sides_and_tops_match_a_ray_box_closed_form() {
    let mut world = room(32, 32, 0.25);
    let cells = [20, 12, 24, 20]; // x in [5, 6], y in [3, 5]
    for row in cells[1]..cells[3] {
        for col in cells[0]..cells[2] {
            world.occupied[row * 32 + col] = true;
        }
    }
    world.furniture.push(Furniture {
        class: 0,
        concept: 0,
        cells,
        height_m: 0.5,
    });
    let s = sim(&world);
    let spec = spec();
    let pose = Pose {
        x_m: 12.5 * 0.25,
        y_m: 16.5 * 0.25,
        yaw_rad: 0.0,
    };
    for labelled in [false, true] {
        let s = s.clone().with_furniture_labels(labelled);
        let frame = render(&s, &pose, spec, &Noise::NONE, 0);
        let (mut side, mut top) = (0, 0);
        for v in 0..spec.height {
            for u in 0..spec.width {
                let (o, dir) = pixel_ray(&spec, &pose, u, v);
                let floor = if dir[2] < 0.0 {
                    o[2] / -dir[2]
                } else {
                    f64::INFINITY
                };
                let Some(t) = ray_box(o, dir, [5.0, 3.0, 0.0], [6.0, 5.0, 0.5]) else {
                    continue;
                };
                if t > floor - 1e-6 {
                    continue;
                }
                let p = [o[0] + t * dir[0], o[1] + t * dir[1], o[2] + t * dir[2]];
                let on = |a: f64, b: f64| (a - b).abs() < 1e-4;
                let faces = [
                    on(p[0], 5.0) || on(p[0], 6.0),
                    on(p[1], 3.0) || on(p[1], 5.0),
                    on(p[2], 0.5) || on(p[2], 0.0),
                ];
                if faces.iter().filter(|&&f| f).count() > 1 {
                    continue; // on an edge: either face may win
                }
                let i = frame.index(u, v);
                assert!(
                    (f64::from(frame.depth_mm[i]) - t * 1000.0).abs() <= 1.0,
                    "pixel ({u}, {v}): {} mm, box at {t} m",
                    frame.depth_mm[i]
                );
                let expected = if labelled { 0 } else { NO_CLASS };
                assert_eq!(frame.class_id[i], expected);
                assert_eq!(frame.confidence[i] > 0, labelled);
                if on(p[2], 0.5) { top += 1 } else { side += 1 }
            }
        }
        assert!(side > 100 && top > 100, "{side} side and {top} top pixels");
    }
}

fn with_object(mut world: World, class: usize, position: [f64; 3]) -> World {
    world.objects.push(PlacedObject { class, position });
    world
}

#[test]
fn an_object_straight_ahead_is_labelled_and_back_projects_onto_itself() {
    let v = Vocabulary::household();
    let cup = v.class_id("cup").unwrap();
    let spec = spec();
    let pose = Pose {
        x_m: 10.5 * 0.25,
        y_m: 16.5 * 0.25,
        yaw_rad: 0.0,
    };
    let position = [pose.x_m + 2.0, pose.y_m, spec.camera_height_m];
    let s = sim(&with_object(room(32, 32, 0.25), cup, position));
    let size = object_size_m("cup");
    let frame = render(&s, &pose, spec, &Noise::NONE, 0);
    let centre = frame.index(spec.width / 2, spec.height / 2);
    assert_eq!(frame.class_id[centre], cup as u16);
    assert_eq!(frame.confidence[centre], 255);
    let back_project = |u: usize, v: usize| {
        let (o, dir) = pixel_ray(&spec, &pose, u, v);
        let d = f64::from(frame.depth_mm[frame.index(u, v)]) / 1000.0;
        [o[0] + d * dir[0], o[1] + d * dir[1], o[2] + d * dir[2]]
    };
    let dist = |p: [f64; 3]| (0..3).map(|k| (p[k] - position[k]).powi(2)).sum::<f64>().sqrt();
    assert!(dist(back_project(spec.width / 2, spec.height / 2)) <= size);
    // Every cup pixel lies on the cup's surface, and there are about as many as its front face
    // covers: (f · size / depth)² with depth = 2 − size / 2.
    let f = spec.focal_length_px();
    let mut count = 0;
    for v in 0..spec.height {
        for u in 0..spec.width {
            if frame.class_id[frame.index(u, v)] == cup as u16 {
                assert!(dist(back_project(u, v)) <= size * 3f64.sqrt() / 2.0 + 0.002);
                count += 1;
            }
        }
    }
    let expected = (f * size / (2.0 - size / 2.0)).powi(2);
    assert!(
        (count as f64 - expected).abs() < 0.25 * expected,
        "{count} pixels, about {expected} expected"
    );
}

#[test]
fn objects_behind_the_camera_or_behind_a_wall_are_not_seen() {
    let v = Vocabulary::household();
    let cup = v.class_id("cup").unwrap();
    let mut world = room(32, 32, 0.25);
    for row in 1..31 {
        world.occupied[row * 32 + 16] = true; // a wall at x in [4, 4.25]
    }
    let world = with_object(world, cup, [5.0, 4.125, 1.0]); // behind it
    let world = with_object(world, cup, [1.0, 4.125, 1.0]); // behind the camera
    let s = sim(&world);
    let pose = Pose {
        x_m: 2.125,
        y_m: 4.125,
        yaw_rad: 0.0,
    };
    let frame = render(&s, &pose, spec(), &Noise::NONE, 0);
    assert!(frame.class_id.iter().all(|&c| c == NO_CLASS));
    let turned = Pose { yaw_rad: PI, ..pose };
    let frame = render(&s, &turned, spec(), &Noise::NONE, 0);
    assert!(frame.class_id.contains(&(cup as u16)));
}

fn chair_ahead() -> (SimWorld, Pose, usize) {
    let v = Vocabulary::household();
    let chair = v.class_id("chair").unwrap();
    let pose = Pose {
        x_m: 10.5 * 0.25,
        y_m: 16.5 * 0.25,
        yaw_rad: 0.0,
    };
    let world = with_object(room(32, 32, 0.25), chair, [pose.x_m + 1.0, pose.y_m, 1.0]);
    (sim(&world), pose, chair)
}

#[test]
fn without_confusion_every_label_is_correct() {
    let (s, pose, chair) = chair_ahead();
    let noise = Noise {
        depth_std_m: 0.01,
        label_confusion: 0.0,
        confidence_mean: 0.8,
        confidence_jitter: 0.1,
    };
    let frame = render(&s, &pose, spec(), &noise, 3);
    let labelled: Vec<usize> = (0..frame.class_id.len())
        .filter(|&i| frame.class_id[i] != NO_CLASS)
        .collect();
    assert!(labelled.len() > 3000, "{} labelled pixels", labelled.len());
    for &i in &labelled {
        assert_eq!(frame.class_id[i], chair as u16);
        let c = f64::from(frame.confidence[i]) / 255.0;
        assert!(
            (0.7 - 0.5 / 255.0..=0.9 + 0.5 / 255.0).contains(&c),
            "confidence {c}"
        );
    }
    for i in 0..frame.class_id.len() {
        assert_eq!(frame.class_id[i] == NO_CLASS, frame.confidence[i] == 0);
    }
}

#[test]
fn confusion_relabels_the_requested_fraction_with_lower_confidence() {
    let (s, pose, chair) = chair_ahead();
    let noise = Noise {
        depth_std_m: 0.0,
        label_confusion: 0.3,
        confidence_mean: 0.8,
        confidence_jitter: 0.05,
    };
    let frame = render(&s, &pose, spec(), &noise, 4);
    let (mut n, mut wrong) = (0usize, 0usize);
    let mut per_class = vec![0usize; s.num_classes()];
    for i in 0..frame.class_id.len() {
        let class = frame.class_id[i];
        if class == NO_CLASS {
            continue;
        }
        n += 1;
        let c = f64::from(frame.confidence[i]) / 255.0;
        if class != chair as u16 {
            wrong += 1;
            per_class[usize::from(class)] += 1;
            assert!((c - 0.4).abs() <= 0.05 + 0.5 / 255.0, "confused confidence {c}");
        } else {
            assert!((c - 0.8).abs() <= 0.05 + 0.5 / 255.0, "correct confidence {c}");
        }
    }
    // Binomial(n, 0.3): five standard deviations.
    let p = wrong as f64 / n as f64;
    let sigma = (0.3 * 0.7 / n as f64).sqrt();
    assert!((p - 0.3).abs() < 5.0 * sigma, "{wrong} of {n} wrong: {p}");
    // The wrong labels spread over all 28 other classes, each about wrong / 28.
    assert_eq!(per_class[chair], 0);
    let mean = wrong as f64 / 28.0;
    for (class, &k) in per_class.iter().enumerate().filter(|&(c, _)| c != chair) {
        assert!(
            (k as f64 - mean).abs() < 5.0 * mean.sqrt(),
            "class {class}: {k}, about {mean}"
        );
    }
}

#[test]
fn depth_noise_has_the_requested_proportional_deviation() {
    let world = room(32, 32, 0.25);
    let s = sim(&world);
    let spec = spec();
    let pose = Pose {
        x_m: 13.5 * 0.25,
        y_m: 17.5 * 0.25,
        yaw_rad: 0.0,
    };
    let d = wall_distance(&world, pose.x_m, pose.y_m, Action::Right);
    let std = 0.01;
    let noise = Noise {
        depth_std_m: std,
        ..Noise::NONE
    };
    let frame = render(&s, &pose, spec, &noise, 5);
    let mut e = Vec::new();
    for v in 0..spec.height {
        for u in 0..spec.width {
            let (_, yn) = normalised(&spec, u, v);
            let z = spec.camera_height_m - yn * d;
            if z > 0.01 && z < WALL_HEIGHT_M - 0.01 {
                e.push(f64::from(frame.depth_mm[frame.index(u, v)]) / 1000.0 / d - 1.0);
            }
        }
    }
    let n = e.len() as f64;
    let mean = e.iter().sum::<f64>() / n;
    let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // The sample mean has sd std / sqrt(n); the sample sd has relative sd about 1 / sqrt(2n).
    assert!(mean.abs() < 5.0 * std / n.sqrt(), "mean relative error {mean}");
    assert!(
        (sd / std - 1.0).abs() < 5.0 / (2.0 * n).sqrt(),
        "sd {sd} for {std}, n {n}"
    );
    let within = e.iter().filter(|x| x.abs() <= std).count() as f64 / n;
    assert!((within - 0.6827).abs() < 0.02, "{within} within one sd");
}

/// First occupied cell along a planar ray by marching in steps of `step` m, and the distance
/// at which it was reached; `None` if the ray leaves the map first.
fn march(world: &SimWorld, o: [f64; 2], dir: [f64; 2], step: f64) -> Option<(usize, f64)> {
    let res = world.resolution_m();
    let mut t = 0.0;
    loop {
        let (x, y) = (o[0] + t * dir[0], o[1] + t * dir[1]);
        let (col, row) = ((x / res).floor(), (y / res).floor());
        if col < 0.0 || row < 0.0 || col >= world.width() as f64 || row >= world.height() as f64 {
            return None;
        }
        let s = row as usize * world.width() + col as usize;
        if world.occupancy()[s] {
            return Some((s, t));
        }
        t += step;
    }
}

#[test]
fn dda_finds_the_same_first_blocked_cell_as_a_fine_march() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut grazes = 0;
    for seed in 0..4 {
        let world = SimWorld::household(seed, 64, 48, 0.125).unwrap();
        let (w, res) = (world.width(), world.resolution_m());
        let free: Vec<usize> = (0..world.occupancy().len())
            .filter(|&s| !world.occupancy()[s])
            .collect();
        for _ in 0..500 {
            let s = free[rng.random_range(0..free.len())];
            let (row, col) = (s / w, s % w);
            let o = [
                (col as f64 + rng.random::<f64>()) * res,
                (row as f64 + rng.random::<f64>()) * res,
            ];
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let dir = [angle.cos(), angle.sin()];
            let step = res * 1e-3;
            let walk: Vec<_> = GridWalk::new(w, world.height(), res, o, dir).collect();
            // The walk is a chain of 4-neighbours with matching exit and entry distances.
            assert_eq!(walk[0].cell, s);
            assert_eq!(walk[0].t_in, 0.0);
            for pair in walk.windows(2) {
                let (a, b) = (pair[0].cell, pair[1].cell);
                assert!(a.abs_diff(b) == 1 || a.abs_diff(b) == w, "{a} -> {b}");
                assert_eq!(pair[0].t_out, pair[1].t_in);
                assert!(pair[0].t_out >= pair[0].t_in);
            }
            let first = walk.iter().find(|c| world.occupancy()[c.cell]);
            let marched = march(&world, o, dir, step);
            match (first, marched) {
                (Some(c), Some((cell, t))) if c.cell == cell => {
                    assert!(
                        c.t_in <= t + 1e-12 && t - c.t_in <= step + 1e-12,
                        "entry {} vs {t}",
                        c.t_in
                    );
                }
                (Some(c), _) if c.t_out - c.t_in < step => grazes += 1, // a corner the march stepped over
                (first, marched) => {
                    panic!("seed {seed}, origin {o:?}, dir {dir:?}: {first:?} vs {marched:?}")
                }
            }
        }
    }
    assert!(grazes < 10, "{grazes} grazing corners");
}

#[test]
fn dda_along_an_axis_visits_each_column_once() {
    let walk: Vec<_> = GridWalk::new(8, 4, 0.5, [0.75, 1.25], [1.0, 0.0]).collect();
    let cells: Vec<usize> = walk.iter().map(|c| c.cell).collect();
    assert_eq!(cells, (17..24).collect::<Vec<_>>());
    assert_eq!(walk[0].t_out, 0.25);
    assert_eq!(walk[6].t_out, 3.25);
    assert_eq!(GridWalk::new(8, 4, 0.5, [-0.1, 1.0], [1.0, 0.0]).count(), 0);
}

/// Brute force for the whole renderer: march each pixel's 3-D ray in depth steps and stop at
/// the first point below the floor, inside a block below its height, or inside an object.
fn march_pixel(world: &SimWorld, o: [f64; 3], dir: [f64; 3], max_d: f64, step: f64) -> Option<(f64, u16)> {
    let res = world.resolution_m();
    let mut d = 0.0;
    while d <= max_d + step {
        let p = [o[0] + d * dir[0], o[1] + d * dir[1], o[2] + d * dir[2]];
        if p[2] < 0.0 {
            return Some((d, NO_CLASS));
        }
        for obj in world.objects() {
            let (lo, hi) = (obj.min(), obj.max());
            if (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]) {
                return Some((d, obj.class));
            }
        }
        let (col, row) = ((p[0] / res).floor(), (p[1] / res).floor());
        if col < 0.0 || row < 0.0 || col >= world.width() as f64 || row >= world.height() as f64 {
            return None;
        }
        if p[2] < world.block_height_m(row as usize * world.width() + col as usize) {
            return Some((d, NO_CLASS));
        }
        d += step;
    }
    None
}

/// Poses that look at objects: 1 m from each object along a grid direction, on a free cell,
/// facing it.
fn poses_facing_objects(world: &SimWorld) -> Vec<Pose> {
    let mut poses = Vec::new();
    for o in world.objects() {
        for action in Action::ALL {
            let yaw = SimWorld::yaw_of(action);
            let at = Pose {
                x_m: o.position[0] - yaw.cos(),
                y_m: o.position[1] - yaw.sin(),
                yaw_rad: yaw,
            };
            let s = world.cell_of(&at);
            let inside = at.x_m > 0.0
                && at.y_m > 0.0
                && at.x_m < world.width() as f64 * world.resolution_m()
                && at.y_m < world.height() as f64 * world.resolution_m();
            if inside && !world.occupancy()[s] {
                poses.push(at);
                break;
            }
        }
    }
    poses
}

#[test]
fn household_frames_agree_with_a_brute_force_ray_march() {
    let spec = CameraSpec {
        width: 80,
        height: 60,
        ..spec()
    };
    let step = 0.002;
    let (mut checked, mut coarse_misses, mut objects) = (0, 0, 0);
    for seed in 0..3 {
        let world = SimWorld::household(seed, 64, 64, 0.125).unwrap();
        let mdp = world.motion_model(0.0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut poses = poses_facing_objects(&world);
        poses.truncate(12);
        let mut pose = world.start_pose(seed);
        for _ in 0..6 {
            poses.push(pose);
            for _ in 0..3 {
                let action = Action::ALL[rng.random_range(0..4)];
                pose = world.step_with(&mdp, &pose, action, rng.random());
            }
        }
        for pose in &poses {
            let frame = render(&world, pose, spec, &Noise::NONE, 0);
            for v in (0..spec.height).step_by(2) {
                for u in (0..spec.width).step_by(2) {
                    let (o, dir) = pixel_ray(&spec, pose, u, v);
                    let i = frame.index(u, v);
                    let got = (frame.depth_mm[i] > 0)
                        .then(|| (f64::from(frame.depth_mm[i]) / 1000.0, frame.class_id[i]));
                    let agrees = |step: f64| {
                        let expected = march_pixel(&world, o, dir, spec.max_range_m, step)
                            .filter(|&(d, _)| d <= spec.max_range_m);
                        let agree = match (got, expected) {
                            (Some((d, c)), Some((e, k))) => c == k && d <= e + 0.001 && e - d <= step + 0.001,
                            (None, None) => true,
                            _ => false,
                        };
                        (agree, expected)
                    };
                    checked += 1;
                    let (agree, expected) = agrees(step);
                    if !agree {
                        // The coarse march can step over a sliver (a ray grazing the far edge of
                        // a table top); a fine one must agree.
                        coarse_misses += 1;
                        let (fine, expected) = agrees(step / 50.0);
                        assert!(
                            fine,
                            "{pose:?} pixel ({u}, {v}): rendered {got:?}, marched {expected:?}"
                        );
                    }
                    if expected.is_some_and(|(_, c)| c != NO_CLASS) {
                        objects += 1;
                    }
                }
            }
        }
    }
    assert!(
        coarse_misses * 1000 < checked,
        "{coarse_misses} of {checked}: the 2 mm march missed"
    );
    assert!(checked > 20_000, "{checked} pixels checked");
    assert!(objects > 500, "{objects} object pixels checked");
}

#[test]
fn step_without_slip_moves_one_cell_and_turns_to_the_move() {
    let world = room(16, 16, 0.25);
    let s = sim(&world);
    let at = |col: usize, row: usize| Pose {
        x_m: (col as f64 + 0.5) * 0.25,
        y_m: (row as f64 + 0.5) * 0.25,
        yaw_rad: 0.3,
    };
    let start = at(5, 5);
    assert_eq!(s.cell_of(&start), 5 * 16 + 5);
    for (action, (col, row), yaw) in [
        (Action::Forward, (5, 4), -FRAC_PI_2),
        (Action::Backward, (5, 6), FRAC_PI_2),
        (Action::Left, (4, 5), PI),
        (Action::Right, (6, 5), 0.0),
    ] {
        for u in [0.0, 0.5, 0.999] {
            let next = s.step(&start, action, 0.0, u).unwrap();
            assert_eq!(
                next,
                Pose {
                    yaw_rad: yaw,
                    ..at(col, row)
                },
                "{action:?}"
            );
            assert_eq!(s.cell_of(&next), row * 16 + col);
        }
    }
    // Into the wall: the robot stays, facing the wall.
    let corner = at(1, 1);
    assert_eq!(
        s.step(&corner, Action::Forward, 0.0, 0.3).unwrap(),
        Pose {
            yaw_rad: -FRAC_PI_2,
            ..corner
        }
    );
    assert_eq!(s.step(&corner, Action::Left, 0.0, 0.3).unwrap().x_m, corner.x_m);
    // Off the cell centre: the move starts from the cell the pose is in.
    let off = Pose {
        x_m: 5.9 * 0.25,
        ..start
    };
    assert_eq!(
        s.step(&off, Action::Forward, 0.0, 0.0).unwrap(),
        Pose {
            yaw_rad: -FRAC_PI_2,
            ..at(5, 4)
        }
    );
    assert!(s.step(&start, Action::Forward, 1.5, 0.0).is_err());
}

#[test]
fn slip_frequencies_match_the_motion_model() {
    let world = room(16, 16, 0.25);
    let s = sim(&world);
    let start = Pose {
        x_m: 5.5 * 0.25,
        y_m: 5.5 * 0.25,
        yaw_rad: 0.0,
    };
    let slip = 0.2;
    let mdp = s.motion_model(slip).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 40_000;
    let mut counts = std::collections::BTreeMap::new();
    for _ in 0..n {
        let next = s.step_with(&mdp, &start, Action::Forward, rng.random());
        assert_eq!(next.yaw_rad, -FRAC_PI_2);
        *counts.entry(s.cell_of(&next)).or_insert(0usize) += 1;
    }
    let centre = 5 * 16 + 5;
    for (cell, p) in [
        (centre - 16, 1.0 - slip),
        (centre - 1, slip / 2.0),
        (centre + 1, slip / 2.0),
    ] {
        let k = counts.get(&cell).copied().unwrap_or(0) as f64;
        let sigma = (n as f64 * p * (1.0 - p)).sqrt();
        assert!(
            (k - n as f64 * p).abs() < 5.0 * sigma,
            "cell {cell}: {k} of {n}, p {p}"
        );
    }
    assert_eq!(counts.len(), 3, "{counts:?}");
    // The thresholds: u < 1 − slip intended, then the first perpendicular move (left), then right.
    assert_eq!(
        s.cell_of(&s.step(&start, Action::Forward, slip, 0.79).unwrap()),
        centre - 16
    );
    assert_eq!(
        s.cell_of(&s.step(&start, Action::Forward, slip, 0.85).unwrap()),
        centre - 1
    );
    assert_eq!(
        s.cell_of(&s.step(&start, Action::Forward, slip, 0.95).unwrap()),
        centre + 1
    );
}

#[test]
fn start_poses_are_deterministic_free_and_clear() {
    let world = SimWorld::household(2, 64, 64, 0.125).unwrap();
    let w = world.width();
    let mut distinct = std::collections::BTreeSet::new();
    for seed in 0..20 {
        let pose = world.start_pose(seed);
        assert_eq!(pose, world.start_pose(seed));
        let s = world.cell_of(&pose);
        assert_eq!(world.cell_centre(s), [pose.x_m, pose.y_m]);
        let (row, col) = (s / w, s % w);
        for r in row - 2..=row + 2 {
            for c in col - 2..=col + 2 {
                assert!(
                    !world.occupancy()[r * w + c],
                    "seed {seed}: ({c}, {r}) near the start is occupied"
                );
            }
        }
        assert!(Action::ALL.iter().any(|&a| SimWorld::yaw_of(a) == pose.yaw_rad));
        distinct.insert(s);
    }
    assert!(distinct.len() > 10);
}

#[test]
fn same_seed_gives_identical_frames_and_scratch_reuse_is_clean() {
    let world = SimWorld::household(7, 64, 64, 0.125).unwrap();
    let noise = Noise {
        depth_std_m: 0.01,
        label_confusion: 0.2,
        confidence_mean: 0.8,
        confidence_jitter: 0.1,
    };
    let spec = spec();
    let a = world.start_pose(1);
    let b = world.start_pose(2);
    let first = render(&world, &a, spec, &noise, 42);
    assert_eq!(first, render(&world, &a, spec, &noise, 42));
    assert_ne!(first, render(&world, &a, spec, &noise, 43));
    // One camera and one frame reused across poses give the same frame as fresh ones.
    let mut camera = Camera::new(spec).unwrap();
    let mut frame = Frame::new(spec.width, spec.height);
    for pose in [b, a] {
        world
            .render(&pose, &mut camera, &noise, 42, frame.view_mut(), None)
            .unwrap();
    }
    assert_eq!(frame, first);
    // The rows' streams do not depend on the threads rendering them.
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        world
            .render(&a, &mut camera, &noise, 42, frame.view_mut(), Some(&pool))
            .unwrap();
        assert_eq!(frame, first, "{threads} threads");
    }
}

#[test]
fn renders_into_larger_buffers_and_refuses_bad_input() {
    let world = sim(&room(16, 16, 0.25));
    let spec = spec();
    let pose = world.start_pose(0);
    let mut camera = Camera::new(spec).unwrap();
    let n = spec.width * spec.height;
    // A loaned sample is MAX_PIXELS long: only the first width · height entries are written.
    let (mut depth, mut class, mut conf) = (vec![7u16; n + 5], vec![7u16; n + 5], vec![7u8; n + 5]);
    let out = FrameMut {
        depth_mm: &mut depth,
        class_id: &mut class,
        confidence: &mut conf,
    };
    world
        .render(&pose, &mut camera, &Noise::NONE, 0, out, None)
        .unwrap();
    assert_eq!((depth[n], class[n], conf[n]), (7, 7, 7));
    assert_eq!(
        render(&world, &pose, spec, &Noise::NONE, 0).depth_mm[..],
        depth[..n]
    );

    let mut short = Frame::new(spec.width, spec.height - 1);
    assert!(matches!(
        world.render(&pose, &mut camera, &Noise::NONE, 0, short.view_mut(), None),
        Err(RenderError::FrameTooSmall {
            buffer: "depth_mm",
            ..
        })
    ));
    let mut frame = Frame::new(spec.width, spec.height);
    let bad = Noise {
        label_confusion: 1.5,
        ..Noise::NONE
    };
    assert!(matches!(
        world.render(&pose, &mut camera, &bad, 0, frame.view_mut(), None),
        Err(RenderError::InvalidNoise {
            field: "label_confusion",
            ..
        })
    ));
    let nan = Pose {
        x_m: f64::NAN,
        ..pose
    };
    assert!(
        world
            .render(&nan, &mut camera, &Noise::NONE, 0, frame.view_mut(), None)
            .is_err()
    );
    for bad in [
        CameraSpec { width: 0, ..spec },
        CameraSpec {
            fov_deg: 180.0,
            ..spec
        },
        CameraSpec {
            max_range_m: 70.0,
            ..spec
        },
        CameraSpec {
            camera_height_m: 0.0,
            ..spec
        },
    ] {
        assert!(Camera::new(bad).is_err(), "{bad:?}");
    }
    let mut w = room(16, 16, 0.25);
    w.objects.push(PlacedObject {
        class: 99,
        position: [1.0, 1.0, 1.0],
    });
    assert!(matches!(
        SimWorld::new(&w, &Vocabulary::household()),
        Err(SimError::UnknownClass { class: 99, .. })
    ));
    let mut full = room(16, 16, 0.25);
    full.occupied.fill(true);
    assert_eq!(
        SimWorld::new(&full, &Vocabulary::household()).unwrap_err(),
        SimError::NoFreeCell
    );
    assert!(matches!(
        SimWorld::household(0, 8, 8, 0.125),
        Err(SimError::World(_))
    ));
}

/// Render times in this build; run in release:
/// `cargo test --release -p sarex-sensor-bridge render_timing -- --ignored --nocapture`.
#[test]
#[ignore = "a measurement, not a check: run in release with --ignored --nocapture"]
fn render_timing() {
    let world = SimWorld::household(0, 64, 64, 0.125).unwrap();
    let mdp = world.motion_model(0.1).unwrap();
    let mut poses = vec![world.start_pose(0)];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    while poses.len() < 64 {
        let action = Action::ALL[rng.random_range(0..4)];
        poses.push(world.step_with(&mdp, poses.last().unwrap(), action, rng.random()));
    }
    let noisy = Noise {
        depth_std_m: 0.01,
        label_confusion: 0.05,
        confidence_mean: 0.8,
        confidence_jitter: 0.1,
    };
    for (width, height) in [(320, 240), (640, 480)] {
        let spec = CameraSpec {
            width,
            height,
            ..CameraSpec::default()
        };
        let mut camera = Camera::new(spec).unwrap();
        let mut frame = Frame::new(width, height);
        // (one thread and two, back to back and after 30 ms idle as between 30 Hz frames)
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let cases = [("no noise", Noise::NONE, None, 0), ("noise", noisy, None, 0)];
        let cases = cases.into_iter().chain([
            ("noise, 2 threads", noisy, Some(&two), 0),
            ("noise, 1 thread after 30 ms idle", noisy, None, 30),
            ("noise, 2 threads after 30 ms idle", noisy, Some(&two), 30),
        ]);
        for (name, noise, threads, idle_ms) in cases {
            let mut times = Vec::new();
            let rounds = if idle_ms > 0 { 3 } else { 20 };
            for round in 0..rounds {
                for pose in &poses {
                    std::thread::sleep(std::time::Duration::from_millis(idle_ms));
                    let t = std::time::Instant::now();
                    world
                        .render(pose, &mut camera, &noise, rng.random(), frame.view_mut(), threads)
                        .unwrap();
                    if round > 0 {
                        times.push(t.elapsed().as_secs_f64() * 1e3);
                    }
                }
            }
            times.sort_by(f64::total_cmp);
            let q = |p: f64| times[((times.len() - 1) as f64 * p) as usize];
            println!(
                "{width}x{height} {name}: median {:.3} ms, p10 {:.3} ms, p90 {:.3} ms, max {:.3} ms ({} frames, {} poses)",
                q(0.5),
                q(0.1),
                q(0.9),
                q(1.0),
                times.len(),
                poses.len()
            );
        }
    }
}

/// The render's rounding is `f64::round` on its range: every half, its neighbours one ulp
/// either side, and a million random values in [0, 2¹⁶], compared with the library's.
#[test]
fn the_render_rounds_as_f64_round_does() {
    let round = super::camera::round_in_range;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut checked = 0;
    for i in 0..=2 * 65_536u32 {
        let half = f64::from(i) * 0.5;
        for x in [half, half.next_down(), half.next_up()] {
            if x >= 0.0 {
                assert_eq!(round(x).to_bits(), x.round().to_bits(), "{x:e}");
                checked += 1;
            }
        }
    }
    for _ in 0..1_000_000 {
        let x: f64 = rng.random::<f64>() * 65_536.0;
        assert_eq!(round(x).to_bits(), x.round().to_bits(), "{x:e}");
    }
    for x in [0.0, 0.49999999999999994, 2f64.powi(52) - 0.5, 2f64.powi(52) - 1.0] {
        assert_eq!(round(x).to_bits(), x.round().to_bits(), "{x:e}");
    }
    assert!(checked > 390_000);
}
