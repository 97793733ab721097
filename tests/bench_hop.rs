//! `sarex bench hop`: the parent/peer protocol of every transport and mode, on tiny runs.

use crate::common::{sarex_ok, spinning};

/// Guards the bench-peer protocol: with `--quick` every size × mode row is measured for the
/// three transports (each through a `sarex bench-peer` child), and nothing is left in shared
/// memory under the run's prefix.
#[test]
fn bench_hop_quick_prints_every_row_and_leaves_no_shared_memory() {
    let _cores = spinning();
    let out = sarex_ok(["bench", "hop", "--quick", "--json"]);
    for size in ["64 B", "4 KiB", "64 KiB", "1 MiB", "4 MiB"] {
        for mode in ["busy", "event"] {
            let row = format!("| {size} | {mode} |");
            assert!(out.contains(&row), "no row `{row}` in:\n{out}");
        }
    }
    assert!(out.contains("stamping"), "no stamping figures in:\n{out}");
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let rows = json["hop"].as_array().expect("hop rows");
    assert_eq!(rows.len(), 10);
    for row in rows {
        for transport in ["bare", "sarex", "uds"] {
            assert!(
                row[transport]["p50_us"].as_f64().is_some_and(|v| v > 0.0),
                "{row}"
            );
        }
        for q in ["p50", "p99"] {
            assert!(
                row["sarex_over_bare_paired"][q].as_f64().is_some_and(|v| v > 0.0),
                "{row}"
            );
        }
    }
    for kind in ["bare_ns", "bare_sarex_settings_ns", "sarex_ns"] {
        assert!(
            json["local_hop_ns"][kind].as_f64().is_some_and(|v| v > 0.0),
            "{json}"
        );
    }
    let prefix = json["prefix"].as_str().expect("the run's prefix");
    let left = sarex_stage_runtime::prefixed_entries(prefix);
    assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
}

/// `--sizes` and `--modes` select rows; a size that is not measured is refused by name.
#[test]
fn bench_hop_selects_rows_and_refuses_an_unknown_size() {
    let _cores = spinning();
    let out = sarex_ok(["bench", "hop", "--quick", "--sizes", "4096", "--modes", "event"]);
    assert!(out.contains("| 4 KiB | event |"), "{out}");
    for other in ["| 4 KiB | busy |", "| 64 B |", "| 1 MiB |"] {
        assert!(!out.contains(other), "`{other}` was not selected:\n{out}");
    }
    let refused = crate::common::sarex(["bench", "hop", "--quick", "--sizes", "100"]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("no payload of 100 bytes"), "{stderr}");
}

/// `--zenoh`: each size's bridged and local hop are measured on the same samples, none lost
/// on the link, the encoded sample growing with the size; neither host's prefix keeps
/// anything.
#[cfg(feature = "zenoh")]
#[test]
fn bench_hop_zenoh_measures_the_bridged_hop_beside_the_local_one() {
    // (alone: a sample not taken within the run fails it, and two hosts' links load both cores)
    let _cores = spinning();
    let out = sarex_ok([
        "bench",
        "hop",
        "--zenoh",
        "--quick",
        "--json",
        "--sizes",
        "64,1048576",
    ]);
    for size in ["| 64 B |", "| 1 MiB |"] {
        assert!(out.contains(size), "no row `{size}` in:\n{out}");
    }
    let json: serde_json::Value =
        serde_json::from_str(out.lines().last().expect("a JSON line")).expect("the last line is JSON");
    let rows = json["hop_zenoh"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "{json}");
    for row in rows {
        let sent = row["sent"].as_u64().expect("sent");
        for hop in ["local", "bridged"] {
            assert_eq!(row[hop]["samples"].as_u64(), Some(sent), "{row}");
            assert!(row[hop]["p50_us"].as_f64().is_some_and(|v| v > 0.0), "{row}");
        }
        assert_eq!(row["lost_on_link"], 0, "{row}");
    }
    let bytes = |i: usize| rows[i]["encoded_bytes"].as_u64().expect("encoded bytes");
    assert!(bytes(0) < 1024 && bytes(1) >= 1 << 20, "{json}");
    for prefix in json["prefixes"].as_array().expect("prefixes") {
        let prefix = prefix.as_str().expect("a prefix");
        let left = sarex_stage_runtime::prefixed_entries(prefix);
        assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
    }
}
