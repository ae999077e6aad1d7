#!/bin/sh
# Records tests/data/replay/lockstep-sim again with this build: after a deliberate change of a
# core's behaviour (or of a message) the replay test names the first tick that changed; when the
# change is meant, run this and commit the new recording with the change.
#
# A 1.6 s lockstep run of the sim profile with a fast step (10° → 70° in 0.6 s, the motor at its
# speed limit) and one fault of each kind, so the replay goes through the holds as well as the
# law: an encoder spike at 0.25 s (rejected as implausible, ridden through), a frozen encoder
# from 0.45 s (the controller's frozen-encoder hold), NaN commands from 1.1 s (the motor guard's
# rejection). About 0.45 MiB. Then the same run on fused feedback (lockstep-fused).
set -eu
cd "$(dirname "$0")/../../.."
cargo build --workspace --bins
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# record NAME [--set ...]: one run into tests/data/replay/NAME, replayed by the four cores
record() {
    name=$1
    shift
    runs="$tmp/$name"
    ./target/debug/polyknee run --lockstep --quiet --duration 1.6 \
        --domain "rr$$${name#lockstep-}" --runs-dir "$runs" \
        --set recorder.plot=false \
        --set 'planner.kind="step"' --set planner.step_at_s=0.05 --set planner.step_rise_s=0.6 \
        --inject encoder:spike@0.25 --inject encoder:freeze@0.45 --inject controller:nan@1.1 "$@"
    dir=$(ls -d "$runs"/*/)
    out=tests/data/replay/$name
    mkdir -p "$out"
    cp "$dir/run.mcap" "$dir/profile.resolved.toml" "$dir/summary.json" "$out/"
    ls -l "$out"
    for s in encoder planner controller motor; do
        ./target/debug/polyknee replay "$s" "$out"
    done
}
record lockstep-sim
# the same run on fused feedback (the drive's motor encoder with the AMT203-V, issue 23)
record lockstep-fused --set 'controller.feedback="fused"'
