//! `sarex bench hop`: the parent/peer protocol of every transport and mode, on tiny runs.

use crate::common::sarex_ok;

/// Guards the bench-peer protocol: with `--quick` every size × mode row is measured for the
/// three transports (each through a `sarex bench-peer` child), and nothing is left in shared
/// memory under the run's prefix.
#[test]
fn bench_hop_quick_prints_every_row_and_leaves_no_shared_memory() {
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
    }
    let prefix = json["prefix"].as_str().expect("the run's prefix");
    let left = sarex_stage_runtime::prefixed_entries(prefix);
    assert!(left.is_empty(), "left behind under {prefix}: {left:?}");
}
