#!/bin/sh
# Rebuilds the bundled recordings and their expected outputs with this checkout's tools.
# Each recording is a live run of pipelines/default.toml (lockstep clock, so deterministic for
# its seed; at most 30 steps) with the sensor's topics and the outputs; the expected file is the outputs
# (semantic states and actions) as JSON lines, which a replay through pipelines/replay.toml
# must reproduce exactly (tests/replay.rs).
set -eu
cd "$(dirname "$0")/.."
cargo build --release --bin sarex
sarex=target/release/sarex
topics='sensor.*,semantic.state,policy.action'
# (at most 30 steps: an episode may take 300, and the files stay a few megabytes)
record() { # name seed
    "$sarex" run pipelines/default.toml --headless --seed "$2" --max-steps 30 --record "recordings/$1.mcap" --topics "$topics"
    "$sarex" export "recordings/$1.mcap" --jsonl --topics semantic.state,policy.action -o "recordings/$1.expected.jsonl"
}
record default 1
record seed3 3
