//! `sarex bench pipeline --quick`: the 30 Hz run and the rate search's machinery, on tiny runs.

use crate::common::sarex_ok;

/// Every section and row of the benchmark is printed (the 30 Hz run's stage table and
/// profile, the search's trials, the verdict lines), its JSON line describes the trials, and
/// no run leaves anything in shared memory.
#[test]
fn bench_pipeline_quick_prints_every_row_and_leaves_no_shared_memory() {
    let out = sarex_ok(["bench", "pipeline", "--quick", "--json"]);
    for stage in ["sensor", "adapter", "semantic", "valuemap", "policy"] {
        assert!(
            out.contains(&format!("| {stage} | ")),
            "no `{stage}` row in:\n{out}"
        );
    }
    for text in [
        "policy.action        end to end",
        "| the file as is | 30 | ",
        // (which rates the search tries depends on how the machine keeps up: any trial row)
        "| trial | ",
        "max sustained",
    ] {
        assert!(out.contains(text), "no `{text}` in:\n{out}");
    }
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let doc = &json["pipeline"];
    assert_eq!(doc["file_rate_hz"], 30.0);
    let trials = doc["trials"].as_array().expect("trials");
    assert!((1..=3).contains(&trials.len()), "{doc}");
    // The verdict line agrees with the JSON: the first rate that failed, or (the three quick
    // runs all keeping up, as a fast machine may) the highest rate tried.
    let verdict = match doc["first_failing_hz"].as_f64() {
        Some(rate) => format!("first failing rate: {rate} Hz, "),
        None => {
            let highest = (trials.iter())
                .filter_map(|t| t["rate_hz"].as_f64())
                .fold(30.0, f64::max);
            format!("no rate failed up to {highest} Hz, the highest tried")
        }
    };
    assert!(out.contains(&verdict), "no `{verdict}` in:\n{out}");
    for trial in trials {
        assert!(trial["frames"].as_u64().is_some_and(|n| n > 0), "{trial}");
        assert!(
            trial["end_to_end"]["count"].as_u64().is_some_and(|n| n > 0),
            "{trial}"
        );
        assert!(trial["sustained"].is_boolean(), "{trial}");
    }
    for prefix in doc["prefixes"].as_array().expect("prefixes") {
        let prefix = prefix.as_str().expect("a prefix");
        let left = sarex_stage_runtime::prefixed_entries(prefix);
        assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
    }
}

/// `sarex bench soak` on a short run: a row per sample with every stage's memory and
/// descriptors, actions in every interval, a PNG plot, a JSON document whose verdict agrees
/// with the exit status, and nothing left in shared memory.
#[test]
fn bench_soak_samples_every_stage_and_draws_its_plot() {
    let dir = crate::common::Scratch::new();
    let plot = dir.path("soak.png");
    let out = crate::common::sarex([
        "bench",
        "soak",
        "--minutes",
        "0.25",
        "--every",
        "5",
        "--json",
        "--plot",
        crate::common::p(&plot),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let json: serde_json::Value = serde_json::from_str(
        stdout
            .lines()
            .find(|l| l.starts_with("{\"soak\""))
            .unwrap_or_else(|| panic!("no JSON line in:\n{stdout}\n{stderr}")),
    )
    .unwrap();
    let soak = &json["soak"];
    let samples = soak["samples"].as_array().unwrap();
    assert!(samples.len() >= 2, "{soak}");
    for sample in samples {
        let processes = sample["processes"].as_array().unwrap();
        let stages: Vec<&str> = processes.iter().map(|p| p["stage"].as_str().unwrap()).collect();
        assert_eq!(stages, crate::common::STAGES, "{sample}");
        for p in processes {
            assert!(p["rss_kib"].as_u64().unwrap() > 1000, "{p}");
            assert!(p["fds"].as_u64().unwrap() >= 3, "{p}");
        }
        assert!(sample["actions"].as_u64().unwrap() > 0, "{sample}");
        assert!(sample["shm_bytes"].as_u64().unwrap() > 0, "{sample}");
    }
    assert_eq!(
        stdout.matches("\n| 0.").count(),
        samples.len(),
        "a table row per sample:\n{stdout}"
    );
    let passed = soak["verdict"]["failures"].as_array().unwrap().is_empty();
    assert_eq!(out.status.success(), passed, "{stdout}\n{stderr}");
    if !passed {
        assert!(stderr.contains("the soak did not hold"), "{stderr}");
    }
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let prefix = soak["run"]["prefix"].as_str().expect("the run's prefix");
    let left = sarex_stage_runtime::prefixed_entries(prefix);
    assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
}

/// `sarex bench pipeline --map`: one row per map side, each a real 30 Hz run of that size
/// (its frames answered), in the JSON too, every run with the `--set` parameters (here a
/// budget no solve keeps: decisions cut in every row); a side the sensor would refuse, or a
/// parameter the file would, is refused first.
#[test]
fn bench_pipeline_by_map_prints_a_row_per_size() {
    let out = sarex_ok([
        "bench",
        "pipeline",
        "--quick",
        "--map",
        "64,96",
        "--set",
        "policy.budget_ms=0.0001",
        "--json",
    ]);
    assert!(out.contains("with --set policy.budget_ms=0.0001\n"), "{out}");
    for side in [64, 96] {
        assert!(
            out.contains(&format!("\n| {side}² | ")),
            "no {side}² row in:\n{out}"
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let rows = json["pipeline_by_map"].as_array().expect("rows");
    assert_eq!(
        rows.iter()
            .map(|r| r["map"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [64, 96]
    );
    for row in rows {
        assert!(
            row["trial"]["end_to_end"]["count"]
                .as_u64()
                .is_some_and(|n| n > 0),
            "{row}"
        );
        assert!(row["valuemap_processing_ms"]["p50"].as_f64().is_some(), "{row}");
        let (cut, decisions) = (row["decisions_cut"].as_u64(), row["decisions"].as_u64());
        assert!(decisions.is_some_and(|d| d > 0) && cut <= decisions, "{row}");
        assert!(
            cut.is_some_and(|c| c > 0),
            "the budget did not reach the run: {row}"
        );
        // (a 20-step episode: the search's outcome is still said, steps and targets)
        let episode = row["episode"].as_str().unwrap_or_default();
        assert!(episode.contains(" steps: "), "{row}");
        let prefix = row["prefix"].as_str().expect("a prefix");
        let left = sarex_stage_runtime::prefixed_entries(prefix);
        assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
    }
    let err = crate::common::sarex_err(["bench", "pipeline", "--quick", "--map", "8"]);
    assert!(err.contains("--map 8: a side must be 16 to 512 cells"), "{err}");
    let err = crate::common::sarex_err(["bench", "pipeline", "--quick", "--set", "policy.budget_ms=-1"]);
    assert!(
        err.contains("--set policy.budget_ms") && err.contains("-1"),
        "{err}"
    );
}

/// `sarex bench pipeline --zenoh --quick`: the one-host run and the run split over two hosts
/// each give a row; the split run's link carried the crossing topics with none lost, and
/// neither run left shared memory behind.
#[cfg(feature = "zenoh")]
#[test]
fn bench_pipeline_zenoh_compares_one_host_with_two() {
    // (alone: ten stage processes and two links starve a recorder running beside them)
    let _cores = crate::common::spinning();
    let out = sarex_ok(["bench", "pipeline", "--zenoh", "--quick", "--json"]);
    for row in ["| 1 | one | ", "| 1 | two (robot + workstation) | "] {
        assert!(out.contains(row), "no `{row}` in:\n{out}");
    }
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let rows = json["pipeline_two_hosts"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "{json}");
    for row in rows {
        let trial = &row["trial"];
        assert!(
            trial["end_to_end"]["count"].as_u64().is_some_and(|n| n > 0),
            "{trial}"
        );
        let prefix = trial["prefix"].as_str().expect("the run's prefix");
        let left = sarex_stage_runtime::prefixed_entries(prefix);
        assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
    }
    let link = &rows[1]["link"];
    let topics = link["topics"].as_array().expect("the split run's link topics");
    for topic in ["sensor.depth", "valuemap.basis"] {
        let t = topics
            .iter()
            .find(|t| t["topic"] == topic)
            .unwrap_or_else(|| panic!("no `{topic}` on the link: {link}"));
        assert!(t["samples"].as_u64().is_some_and(|n| n > 0), "{t}");
        assert_eq!(t["lost_on_link"], 0, "{t}");
    }
}

/// `sarex bench pipeline --foxglove --quick`: the unwatched and the watched run each give a
/// row; the watched run's viewer, subscribed to every channel, received the map, the actions
/// and the depth images; neither run left shared memory behind.
#[cfg(feature = "foxglove")]
#[test]
fn bench_pipeline_foxglove_compares_a_watched_run_with_an_unwatched_one() {
    // (alone: the view converts every frame to JSON, which starves a recorder beside it)
    let _cores = crate::common::spinning();
    let out = sarex_ok(["bench", "pipeline", "--foxglove", "--quick", "--json"]);
    for row in ["| 1 | none | ", "| 1 | one | ", "p99 with a viewer / without: **"] {
        assert!(out.contains(row), "no `{row}` in:\n{out}");
    }
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let rows = json["pipeline_foxglove"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "{json}");
    for row in rows {
        let prefix = row["trial"]["prefix"].as_str().expect("the run's prefix");
        let left = sarex_stage_runtime::prefixed_entries(prefix);
        assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
    }
    assert_eq!(rows[0]["viewer_messages"], serde_json::Value::Null);
    let seen = &rows[1]["viewer_topics"];
    for topic in [
        "sensor.map/foxglove",
        "policy.action/foxglove",
        "sensor.depth/foxglove",
    ] {
        assert!(seen[topic][0].as_u64().is_some_and(|n| n > 0), "{topic}: {seen}");
    }
    let actions = rows[1]["trial"]["end_to_end"]["count"].as_u64().expect("actions");
    assert!(
        seen["policy.action/foxglove"][0].as_u64() <= Some(actions),
        "{seen}"
    );
    assert!(json["p99_ratio"].as_f64().is_some_and(|r| r > 0.0), "{json}");
}

/// `sarex bench decide --quick`: a row per solver variant on the map asked for, the baseline
/// at 1.00× and agreeing with itself, every variant deciding every step, decisions cut only
/// where there is a budget, the default's sweeps and actions the same on two threads and
/// without the AVX2 copies; a side out of range is refused by name.
#[test]
fn bench_decide_quick_solves_one_episode_with_every_variant() {
    let out = sarex_ok(["bench", "decide", "--quick", "--map", "128"]);
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with("| 128² | ")).collect();
    assert_eq!(rows.len(), 10, "a row per variant in:\n{out}");
    assert!(rows[4].contains("coarse first start"), "{}", rows[4]);
    assert!(
        rows[5].contains("new targets (the stage's default)"),
        "{}",
        rows[5]
    );
    assert!(
        rows[6].contains("4 ms budget") && rows[7].contains("2 ms budget"),
        "{out}"
    );
    // the default on two threads: the same sweeps and actions as on one
    let columns = |row: &str| -> Vec<String> { row.split('|').map(|c| c.trim().to_string()).collect() };
    let (one, two) = (columns(rows[5]), columns(rows[8]));
    assert!(rows[8].contains("two threads"), "{}", rows[8]);
    assert_eq!((&one[5], &one[6], &one[9]), (&two[5], &two[6], &two[9]), "{out}");
    // and in the baseline instructions (no AVX2 copies): the same sweeps and actions again
    let baseline = columns(rows[9]);
    assert!(rows[9].contains("baseline instructions"), "{}", rows[9]);
    assert_eq!(
        (&one[5], &one[6], &one[9]),
        (&baseline[5], &baseline[6], &baseline[9]),
        "{out}"
    );
    assert!(
        rows[0].contains("(baseline)") && rows[0].contains("| 1.00×, 1.00× |"),
        "{}",
        rows[0]
    );
    for row in &rows {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let decisions: usize = cells[3].parse().expect("decisions");
        assert!(decisions > 0, "{row}");
        let cut: usize = cells[4].parse().expect("decisions cut");
        assert!(cut <= decisions && (row.contains("budget") || cut == 0), "{row}");
        let agree = cells[9];
        assert!(agree.ends_with(&format!("of {decisions}")), "{row}");
    }
    let err = crate::common::sarex_err(["bench", "decide", "--quick", "--map", "3"]);
    assert!(err.contains("--map 3"), "{err}");
}

/// `sarex bench record --quick`: a row per payload and compression, each a loss-free rate
/// (or said to be lossy) beside its two writer-alone baselines, the latency row of the
/// realtime file, and nothing left behind: not the recordings, not the shared memory.
#[test]
fn bench_record_quick_measures_every_payload_and_compression_and_cleans_up() {
    let _alone = crate::common::spinning();
    let scratch = crate::common::Scratch::new();
    let dir = scratch.path("recordings");
    std::fs::create_dir_all(&dir).unwrap();
    let shm_before = sarex_entries();
    let out = sarex_ok(["bench", "record", "--quick", "--dir", crate::common::p(&dir)]);
    for payload in [
        "ActionCommand",
        "OccupancyMap",
        "ValueGrid 458 × 458, smooth",
        "ValueGrid 458 × 458, random",
    ] {
        for compression in ["none", "zstd", "zstd:-3", "lz4"] {
            let row = out
                .lines()
                .find(|l| {
                    l.starts_with(&format!("| {payload}")) && l.contains(&format!(" | {compression} | "))
                })
                .unwrap_or_else(|| panic!("no {payload} / {compression} row in:\n{out}"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            let rate = cells[4];
            assert!(
                rate == "lossy" || rate.parse::<f64>().is_ok_and(|r| r > 0.0),
                "{row}"
            );
            for baseline in [cells[7], cells[8]] {
                assert!(baseline.parse::<f64>().is_ok_and(|r| r > 0.0), "{row}");
            }
        }
    }
    assert!(
        out.contains("| `pipelines/realtime.toml` (30 steps) | 1 | "),
        "{out}"
    );
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "the bench left files in {}",
        dir.display()
    );
    let left: Vec<_> = sarex_entries().difference(&shm_before).cloned().collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

/// The names under /dev/shm of the benchmark's prefixes (`sxb<pid>_`).
fn sarex_entries() -> std::collections::BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.contains("sxb"))
                .collect()
        })
        .unwrap_or_default()
}
