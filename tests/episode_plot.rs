//! Seeing an episode: `sarex run --plot`, `sarex play --plot` and `sarex export --plot` draw
//! the map, the world's objects with their labels and the robot's path, from real runs; the
//! replay republishes the recorded world truth.

use std::collections::BTreeSet;
use std::ops::ControlFlow;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use sarex_core::generate::vocabulary::Vocabulary;
use sarex_record::codec::{self, Decoded};

use crate::common::{Scratch, assert_clean, p, sarex_ok, summary, wait_bounded};
use crate::pipeline_run::{pipeline, run_command};

/// The stroke of the robot's path in the plot (`PATH`, rgb(0, 70, 200)).
const PATH_STROKE: &str = "stroke=\"#0046C8\"";

/// The class names of the objects the simulated world of `seed` holds (the default
/// pipeline's sensor parameters), computed without running anything.
fn world_labels(seed: u64) -> BTreeSet<String> {
    let setup = sarex_eval::episode::Setup::from_pipeline(&pipeline("default.toml"), &[]).unwrap();
    let sim = sarex_sensor_bridge::bridge::Simulation::new(&setup.sensor, seed).unwrap();
    let names = Vocabulary::household().class_names();
    sim.world()
        .objects()
        .iter()
        .map(|o| names[usize::from(o.class)].clone())
        .collect()
}

/// Every message of `topic` in the recording, decoded.
fn decoded(recording: &Path, topic: &str) -> Vec<Decoded> {
    let bytes = std::fs::read(recording).unwrap();
    let mut out = Vec::new();
    let outcome = sarex_record::read::read_messages(&bytes, |m| {
        if m.channel.topic == topic {
            let schema = &m.channel.schema.as_ref().unwrap().name;
            out.push(codec::decode(schema, m.data).unwrap().1);
        }
        ControlFlow::Continue(())
    });
    assert!(outcome.is_intact(), "{}: {outcome:?}", recording.display());
    out
}

/// The robot's cells, frame by frame, of a recording's `sensor.pose`.
fn path_cells(recording: &Path) -> Vec<u32> {
    decoded(recording, "sensor.pose")
        .into_iter()
        .map(|d| match d {
            Decoded::Pose(pose) => pose.cell,
            other => panic!("not a pose: {other:?}"),
        })
        .collect()
}

/// Checks that the SVG `svg` names every label of `labels` as a text of its own, and draws
/// the path `cells`: one segment of the path's stroke per distinct step (each drawn once),
/// plus the legend's swatch, and the legend's frame count.
fn assert_drawn(svg: &str, labels: &BTreeSet<String>, cells: &[u32]) {
    let texts: BTreeSet<&str> = svg.lines().map(str::trim).collect();
    for label in labels {
        assert!(texts.contains(label.as_str()), "no label `{label}` in the plot");
    }
    let steps: BTreeSet<(u32, u32)> = cells
        .windows(2)
        .filter(|w| w[0] != w[1])
        .map(|w| (w[0].min(w[1]), w[0].max(w[1])))
        .collect();
    assert!(steps.len() >= 3, "a path of a few steps, not {steps:?}");
    let strokes = svg
        .lines()
        .filter(|l| l.contains(PATH_STROKE) && l.contains("<polyline"))
        .count();
    assert_eq!(strokes, steps.len() + 1, "path segments (and the legend's line)");
    assert!(
        svg.contains(&format!("robot&apos;s path ({} frames)", cells.len())),
        "the legend counts the path's frames"
    );
}

#[test]
fn run_plot_draws_the_objects_of_the_simulated_world_and_the_robots_path() {
    let labels = world_labels(3);
    assert!(labels.len() >= 5, "a household, not {labels:?}");
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let plot = dir.path("episode.svg");
    let _cores = crate::common::recording();
    let mut command = run_command(&pipeline("default.toml"), &run_dir);
    command
        .args(["--seed", "3", "--max-steps", "20", "--plot"])
        .arg(&plot);
    let child = command.spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_clean(&run_dir, pid);
    assert!(
        stdout.contains(&format!("episode plot: {}", plot.display())),
        "{stdout}"
    );
    let svg = std::fs::read_to_string(&plot).unwrap();
    // The path as the run recorded it for the plot (kept with the run directory).
    let cells = path_cells(&run_dir.join("episode.mcap"));
    assert_eq!(
        u64::from(cells[0]),
        summary(&run_dir, "sensor")["start"]["cell"].as_u64().unwrap()
    );
    assert_eq!(cells.len(), 20, "one pose per frame of the 20 steps");
    assert_drawn(&svg, &labels, &cells);
    assert!(svg.contains("seed 3"), "the title names the seed");
    assert!(!svg.contains("no ground truth"), "the run has its truth");
}

#[test]
fn a_replay_republishes_the_recorded_truth_and_play_and_export_plot_it() {
    let labels = world_labels(3);
    let dir = Scratch::new();
    let _cores = crate::common::recording();
    // A recording of every topic (the world truth among them), which the run's plot reads
    // instead of recording its own.
    let recording = dir.path("run.mcap");
    let run_dir = dir.path("run");
    let run_plot = dir.path("run.svg");
    let mut command = run_command(&pipeline("default.toml"), &run_dir);
    command
        .args(["--seed", "3", "--max-steps", "12", "--record"])
        .arg(&recording)
        .arg("--plot")
        .arg(&run_plot);
    let child = command.spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_clean(&run_dir, pid);
    assert!(
        !run_dir.join("episode.mcap").exists(),
        "the plot read the --record file"
    );
    let truth = decoded(&recording, "sensor.truth");
    assert_eq!(truth.len(), 1, "the truth goes with the map: frame 0 of 12");
    let run_svg = std::fs::read_to_string(&run_plot).unwrap();
    assert_drawn(&run_svg, &labels, &path_cells(&recording));

    // Replayed: the truth is published again, unchanged, and the replay's plot labels the
    // objects with it.
    let replayed = dir.path("replayed.mcap");
    let play_dir = dir.path("play");
    let play_plot = dir.path("play.svg");
    let child = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("play")
        .arg(&recording)
        .args(["--as-fast-as-possible", "--headless", "--record"])
        .arg(&replayed)
        .args(["--record-topics", "sensor.truth", "--run-dir"])
        .arg(&play_dir)
        .arg("--plot")
        .arg(&play_plot)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_clean(&play_dir, pid);
    assert_eq!(decoded(&replayed, "sensor.truth"), truth);
    let play_svg = std::fs::read_to_string(&play_plot).unwrap();
    assert_drawn(&play_svg, &labels, &path_cells(&play_dir.join("episode.mcap")));
    assert!(
        play_svg.contains("replay of run.mcap"),
        "the title names the recording"
    );

    // The recording itself, exported as a picture only (no -o).
    let export_plot = dir.path("export.png");
    let stdout = sarex_ok(["export", p(&recording), "--plot", p(&export_plot)]);
    assert!(stdout.contains("episode plot:"), "{stdout}");
    let png = std::fs::read(&export_plot).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let export_svg = dir.path("export.svg");
    sarex_ok(["export", p(&recording), "--plot", p(&export_svg)]);
    let svg = std::fs::read_to_string(&export_svg).unwrap();
    assert_drawn(&svg, &labels, &path_cells(&recording));
    assert!(svg.contains("(run.mcap)"), "the title names the file");
}

#[test]
fn a_plot_path_that_is_neither_svg_nor_png_fails_before_anything_starts() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let out = run_command(&pipeline("default.toml"), &run_dir)
        .args(["--max-steps", "5", "--plot", "episode.jpg"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".svg or .png"));
    assert!(!run_dir.exists(), "no run was started");
    let err = crate::common::sarex_err(["export", "missing.mcap", "--plot", "x.pdf"]);
    assert!(err.contains(".svg or .png"), "{err}");
}
