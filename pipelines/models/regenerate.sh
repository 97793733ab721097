#!/usr/bin/env bash
# Regenerates the models the bundled pipelines use, with the foundation's own tools.
# Deterministic: the same seeds give the same models (the weights files also record how long
# learning took, which varies).
set -euo pipefail
cd "$(dirname "$0")"
sarex() { cargo run --quiet --release -- "$@"; }
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT

# Semantic model over the household vocabulary, in the simulator's class order.
objects=table,chair,plate,fork,knife,spoon,bowl,glass,cup,mug,bottle,stove,pan,pot,cutting_board,desk,monitor,keyboard,mouse,laptop,notebook,pen,lamp,sofa,book,sink,sponge,detergent,broom
concepts=eating,drinking,cooking,working,reading,cleaning
sarex gen scenes --count 5000 --seed 1 --out "$tmp/scenes.jsonl"
sarex learn semantics --scenes "$tmp/scenes.jsonl" --objects "$objects" --concepts "$concepts" --out household.json

# The detection model of the value map stage (per class p_d by range, on the floor and on a
# table's top): measured on random walks in generated households, seeds 2000-2059 (apart from
# the seeds evaluated on). The weights below are learned over the basis it shapes.
cargo run --quiet --release -p sarex-eval --example calibrate -- detector.json ../default.toml

# The default pipeline's LfD-IRL weights: from demonstrations of the search task itself, the
# oracle (which knows where the targets are) in 32 generated households, seeds 10000-10031
# (apart from the seeds evaluated on), over the basis the value map stage builds. Needs the
# semantic model above.
sarex learn explore --pipeline ../default.toml --episodes 32 --first-seed 10000 --out weights-lfd.json

# The projection and max-ent pipelines' weights, from the same demonstrations: both match the
# oracle's discounted feature expectations, estimated by running the policy in households
# 10000-10031 (8 candidates each, a few minutes).
for method in projection maxent; do
  sarex learn explore --method "$method" --pipeline ../default.toml --episodes 32 --first-seed 10000 --out "weights-$method.json"
done

# The same two learners on the seed's static basis: 32 expert demonstrations of a known reward
# on one generated house (sarex gen demos). `sarex eval explore` runs them as
# projection-static and maxent-static, beside the task-learned ones.
sarex gen demos --seed 1 --count 32 --length 40 --out "$tmp/demos.jsonl" --basis-out "$tmp/basis.json"
for method in projection maxent; do
  sarex learn reward --method "$method" --demos "$tmp/demos.jsonl" --basis "$tmp/basis.json" --out "weights-$method-static.json"
done
