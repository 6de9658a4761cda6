#!/usr/bin/env bash
# The exact commands that produced artifacts/ (run from the repository root with the venv active).
# Usage: artifacts/reproduce.sh [b_ppo|b_dqn|c_evolved|c_thesis|a|d_ppo|d_dqn|measurements|v23|zoo|budgets|analyze|all]
# Stores go to $DIR (default /tmp/symreward-repro), never into the repository; every stage
# takes --resume, so a killed stage continues where it stopped, across sessions.
# Wall times: the 2-core development machine, each chain pinned to one core (taskset -c N) while
# the other core ran another chain; B's PPO half used both cores (training.backend=processes).
set -euo pipefail
DIR=${DIR:-/tmp/symreward-repro}
OUT=${OUT:-artifacts}
mkdir -p "$DIR"
EVOLVED="abs(mul(abs(neg(mul(-0.231, omega))), mul(-0.087, -0.57)))"  # B/ppo/search-evolve's best (b_ppo)
THESIS="mul(theta, sub(sub(theta, omega), omega))"                     # the thesis's published function

export_store() {  # export_store STORE OUTDIR: tables, figures and summary.json of one store
  mkdir -p "$OUT/$2"
  symreward analyze "$DIR/$1.db" --stats --latex "$OUT/$2/tables" --figures "$OUT/$2/figures" \
    --json > "$OUT/$2/summary.json"
}
b_ppo() {  # B, PPO half, at the thesis's scale: each search 20 runs x 500 x 15 (thesis preset,
  # reuse within a run); the six arms 20 seeds (42-61) x 500k. Evolution 45 min, random search
  # 76 min, the arms 4 min (both cores, with other jobs on them).
  symreward experiment run B --algo ppo --db "$DIR/b.db" --set training.backend=processes --resume
}
b_dqn() {  # B, DQN half: searches at --scale 0.02 (20 runs x 10 x 15 each; scale 1 would take
  # about 16 core-hours here), final trainings at full size (20 seeds x 500k). 67 min, one core.
  symreward experiment run B --algo dqn --db "$DIR/b_dqn.db" --scale 0.02 --final-seeds 20 \
    --final-steps 500000 --resume
}
c_evolved() {  # C with B's best evolved PPO function: 8 envs x 3 arms x 20 seeds x 500k. 8.2 min, one core.
  symreward experiment run C --db "$DIR/c_evolved.db" --expr "$EVOLVED" --resume
}
c_thesis() {  # C with the thesis's function, the same design. 8.7 min, one core.
  symreward experiment run C --db "$DIR/c_thesis.db" --expr "$THESIS" --resume
}
a() {  # A1-A4 at --scale 0.04 (10 runs per configuration, equal budgets within each experiment:
  # A1 10 x 30, 12 x 25, 20 x 15; A2-A4 20 x 15). About 4 min per experiment, one core.
  for name in A1 A2 A3 A4; do
    symreward experiment run "$name" --db "$DIR/a.db" --scale 0.04 --resume
  done
}
d_ppo() {  # D's PPO cells at scale 1: per env an evolution and a random search (10 runs x 100 x 10),
  # eight arms x 20 seeds x 1M steps. 50 min, one core (the test suite ran beside it for 13 min).
  symreward experiment run D --algo ppo --db "$DIR/d_ppo.db" --resume
}
d_dqn() {  # D's DQN cells at --scale 0.05 (10 runs x 5 x 10 per search), final trainings at the
  # Zoo's budgets on 20 seeds (one store per env, so each keeps its own budget). MountainCar 34 min,
  # one core
  symreward experiment run D --algo dqn --env MountainCar-v0 --db "$DIR/d_dqn_mc.db" --scale 0.05 \
    --final-seeds 20 --final-steps 120000 --resume
  # Acrobot's DQN cell ran smaller still, for the session's time: 3 runs per search (--set runs=3,
  # which moves its run seeds to 108-113) and arms on 10 seeds (42-51). 54 min, one core.
  symreward experiment run D --algo dqn --env Acrobot-v1 --db "$DIR/d_dqn_ac.db" --scale 0.05 \
    --final-seeds 10 --final-steps 100000 --set runs=3 --resume
}
measurements() {  # the Measurements section: B at scale 0.1 and C with all three metrics and the
  # constant controls (artifacts/bc_metrics), then V at its default size (artifacts/v)
  symreward experiment run B --db "$DIR/bcm.db" --scale 0.1 --final-seeds 10 --final-steps 500000 --resume
  symreward experiment run C --db "$DIR/bcm.db" --final-seeds 10 --final-steps 500000 --resume
  symreward experiment run V --db "$DIR/v.db" --resume
  export_store bcm bc_metrics
  export_store v v
  python artifacts/measurements_table.py > "$OUT/measurements.txt"
}
v23() {  # V again on today's pipeline (issue 23), its default size with the paired settings (4
  # common seeds, absolute and relative) beside schedules x budgets; both cores (V's own
  # training.backend = processes). PPO 10 min, DQN 20 min, 2026-12-22, commit f5dc727.
  symreward experiment run V --db "$DIR/v23.db" --resume
  export_store v23 v23
}
zoo() {  # issue 24: unshaped PPO and DQN at the RL Zoo's settings and budgets, 10 seeds, one
  # greedy evaluation of 100 episodes at the end, against the Zoo's benchmark.md. PPO 1.5-2 min
  # per env; DQN Acrobot ~20 min, MountainCar ~15 min (one core each), 2026-12-22, commit 37d1084.
  for cell in "Acrobot-v1 ppo 999424" "MountainCar-v0 ppo 999936" "Acrobot-v1 dqn 100000" \
              "MountainCar-v0 dqn 120000"; do
    set -- $cell
    [ -f "$DIR/zoo/$1_$2/config.json" ] || symreward train --env "$1" --algo "$2" --seeds 0-9 \
      --steps "$3" --eval-every "$3" --eval-episodes 100 --out "$DIR/zoo/$1_$2" --json > /dev/null
  done
  # MountainCar DQN against Stable-Baselines3 itself (issue 24: where we fall short, find out
  # why): ours with SB3's smooth L1 loss and clipping at norm 10 (commit 18b88cd, 15.6 min), and
  # SB3 2.9.2's own DQN at the same settings (needs `pip install stable-baselines3`; ~6 min a
  # seed), each on one core, 2026-12-22.
  [ -f "$DIR/zoo/sb3like/MountainCar-v0_dqn/config.json" ] || symreward train \
    --env MountainCar-v0 --algo dqn --seeds 0-9 --steps 120000 --eval-every 120000 \
    --eval-episodes 100 --set training.dqn.td_loss=smooth_l1 --set training.dqn.max_grad_norm=10 \
    --out "$DIR/zoo/sb3like/MountainCar-v0_dqn" --json > /dev/null
  python artifacts/zoo_sb3.py MountainCar-v0 --seeds 0-9 --out "$DIR/zoo/sb3"
  python artifacts/zoo_table.py "$DIR/zoo" --out "$OUT/zoo" --commit "$(git rev-parse --short HEAD)" \
    --sb3 "$DIR/zoo/sb3/MountainCar-v0_dqn_sb3.json" --sb3-like "$DIR/zoo/sb3like/MountainCar-v0_dqn" \
    --sb3-like-commit "$(git rev-parse --short HEAD)"
}
budgets() {  # issue 24: the fitness budgets with signal (artifacts/signal_budgets.py), 5 seeds per
  # arm; resumes cell by cell. PPO ~3 min per env, DQN 15-25 min per env, one core.
  python artifacts/signal_budgets.py --out "$OUT/signal_budgets" --seeds 5
}
analyze() {
  for s in b:b_ppo b_dqn:b_dqn c_evolved:c_evolved c_thesis:c_thesis a:a d_ppo:d_ppo \
           d_dqn_mc:d_dqn_mc d_dqn_ac:d_dqn_ac; do
    export_store "${s%%:*}" "${s#*:}"
  done
  python artifacts/results_table.py > "$OUT/results.txt"
}
case "${1:-all}" in
  b_ppo|b_dqn|c_evolved|c_thesis|a|d_ppo|d_dqn|measurements|v23|zoo|budgets|analyze) "$1" ;;
  all) (b_ppo; b_dqn; c_evolved; c_thesis) & (a; d_ppo; d_dqn) & wait; analyze ;;
  *) echo "unknown stage: $1" >&2; exit 2 ;;
esac
