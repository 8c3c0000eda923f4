#!/usr/bin/env bash
# The studies of issue 25 on the reference's learner, in the order they are run. Each line resumes
# from what benchmarks/results holds (points measured are skipped, unfinished runs continue from
# their committed checkpoint.pt), so the script can be started again on any machine.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
study() { $PY benchmarks/learning_study.py "$@"; }
# 1. Flat PPO, paper preset, PointTSP, to 2 M frames (the earlier learner's plateau was 4.3 there).
study --methods ppo-0.99 --frames 1000000 2000000
# 2. TimedTSP: flat PPO, Zone-goals, xy-goals, 3 seeds to 2 M frames (breadth-first).
study --task TimedTSP --methods ppo-0.99 zone-goals xy-goals --seeds 0 1 2 --frames 1000000 2000000
# 3. Which row of the reference's learner holds flat PPO back on PointTSP: each put back alone as the
#    earlier learner had it (value_coef 0.25 is the earlier 1/2 on (V - R)^2), to 2 M frames.
study --methods ppo-0.99+init=pytorch ppo-0.99+entropy=sum ppo-0.99+horizon_end=bootstrap \
    ppo-0.99+stagger_starts=false ppo-0.99+value_coef=0.25 --frames 1000000 2000000 --finish
# 3b. How far one PointTSP curve moves between training seeds (the ablation's runs are one seed each,
#     and a changed row changes training's whole random course): the reference learner's seeds 1 and 2
#     to 2 M frames; and the reference's own collection, 16 envs x 4 000 steps (whole episodes).
study --methods ppo-0.99 --seeds 1 2 --frames 1000000 2000000 --finish
study --methods ppo-0.99+num_envs=16 --frames 1000000 2000000 --finish
# 3c. No row alone moved the return outside the seeds' spread (0.53-2.16 at 2 M): all five put back
#     together, the earlier learner but for its float path, seeds 0 and 1 to 2 M frames (the earlier
#     learner's own seed 0 had 4.27 there): is the gap the rows together, or one seed's luck?
study --methods ppo-0.99+init=pytorch+entropy=sum+horizon_end=bootstrap+stagger_starts=false+value_coef=0.25 \
    --seeds 0 1 --frames 1000000 2000000 --finish
# 3d. The reference's own collection returned 2.76 at 2 M frames on seed 0, above the staggered
#     256 x 250's three seeds (0.53-2.16): its seeds 1 and 2 to 2 M, to tell a batch shape's effect
#     (whole-episode GAE against a bootstrap every 250 steps) from a seed's.
study --methods ppo-0.99+num_envs=16 --seeds 1 2 --frames 1000000 2000000 --finish
# 4a. PointTSP flat PPO seed 0 on to 5 M frames before TimedTSP's hierarchies go on: its first point
#     past 2 M is what the README's plateau verdict needs (the earlier learner's ran flat from 2 to 5 M).
study --methods ppo-0.99 --frames 1000000 2000000 5000000
# 4. TimedTSP seed 0 on to 5 M frames; seeds 1 and 2 end at 2 M.
study --task TimedTSP --methods ppo-0.99 zone-goals xy-goals --seeds 0 1 2 \
    --frames 1000000 2000000 5000000 --until 1=2000000 2=2000000 --finish
# 5. PointTSP flat PPO on to 10 M frames.
study --methods ppo-0.99 --frames 1000000 2000000 5000000 10000000 --finish
