//! `sarex eval explore` and `sarex learn explore`: the in-process episode is the episode the
//! stage processes run.

use std::time::Duration;

use crate::common::{Scratch, assert_clean, p, sarex_ok, wait_bounded};
use crate::pipeline_run::{pipeline, run_command};

/// Per frame (action, status) of a recording's `policy.action`, via `sarex export --jsonl`.
fn recorded_actions(dir: &Scratch, recording: &std::path::Path) -> Vec<(u64, u64)> {
    let lines = dir.path("actions.jsonl");
    sarex_ok([
        "export",
        p(recording),
        "--jsonl",
        "--topics",
        "policy.action",
        "-o",
        p(&lines),
    ]);
    let text = std::fs::read_to_string(&lines).unwrap();
    let mut by_frame: Vec<(u64, (u64, u64))> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .map(|v| {
            let payload = &v["payload"];
            (
                v["frame"].as_u64().unwrap(),
                (
                    payload["action"].as_u64().unwrap(),
                    payload["status"].as_u64().unwrap(),
                ),
            )
        })
        .collect();
    by_frame.sort_by_key(|f| f.0);
    for (k, (frame, _)) in by_frame.iter().enumerate() {
        assert_eq!(*frame, k as u64, "one action per frame, in order");
    }
    by_frame.into_iter().map(|(_, a)| a).collect()
}

#[test]
fn the_in_process_episode_takes_the_actions_of_the_stage_processes() {
    let dir = Scratch::new();
    for seed in [3u64, 4, 7] {
        // In process.
        let episodes = dir.path(&format!("episodes-{seed}.jsonl"));
        let s = seed.to_string();
        sarex_ok([
            "eval",
            "explore",
            "--pipeline",
            p(&pipeline("default.toml")),
            "--episodes",
            "1",
            "--first-seed",
            &s,
            "--policies",
            "lfd",
            "--episodes-out",
            p(&episodes),
        ]);
        let text = std::fs::read_to_string(&episodes).unwrap();
        let episode: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        let in_process: Vec<(u64, u64)> = episode["actions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| (a[0].as_u64().unwrap(), a[1].as_u64().unwrap()))
            .collect();
        // Real processes, recorded.
        let _cores = crate::common::recording();
        let recording = dir.path(&format!("run-{seed}.mcap"));
        let run_dir = dir.path(&format!("run-{seed}"));
        let mut command = run_command(&pipeline("default.toml"), &run_dir);
        command
            .args(["--seed", &s, "--record"])
            .arg(&recording)
            .args(["--topics", "policy.action"]);
        let child = command.spawn().unwrap();
        let pid = child.id();
        let out = wait_bounded(child, Duration::from_secs(300));
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_clean(&run_dir, pid);
        let processes = recorded_actions(&dir, &recording);
        assert!(
            in_process.len() > 5,
            "seed {seed}: a real episode, not an empty one"
        );
        assert_eq!(
            in_process.len(),
            processes.len(),
            "seed {seed}: frames in process and in the pipeline"
        );
        for (frame, (a, b)) in in_process.iter().zip(&processes).enumerate() {
            assert_eq!(a, b, "seed {seed}, frame {frame}: (action, status)");
        }
    }
}
