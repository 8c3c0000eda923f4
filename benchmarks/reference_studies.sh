#!/usr/bin/env bash
# The studies of issue 25 on the reference's learner, in the order they are run; each line resumes
# from what benchmarks/results holds (points measured are skipped, unfinished runs continue from
# their committed checkpoint.pt), so the script can be started again on any machine.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
# Flat PPO, paper preset, PointTSP: is the plateau at 4.3 (earlier learner, 2 M frames) gone?
$PY benchmarks/learning_study.py --methods ppo-0.99 --frames 1000000 2000000
# TimedTSP: flat PPO, Zone-goals, xy-goals, 3 seeds to 2 M frames, seed 0 on to 5 M.
$PY benchmarks/learning_study.py --task TimedTSP --methods ppo-0.99 zone-goals xy-goals --seeds 0 1 2 \
    --frames 1000000 2000000 5000000 --until 1=2000000 2=2000000 --finish
# PointTSP flat PPO on to 10 M frames.
$PY benchmarks/learning_study.py --methods ppo-0.99 --frames 1000000 2000000 5000000 10000000 --finish
