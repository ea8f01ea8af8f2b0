# The shipped model's configuration (2 cores with bf16 units). 57 min 38 s from a fresh dataset on
# this 2-core machine: 14.4 min caching three copies per frame, then phase 1 and 13,950 phase-2
# steps at 0.18 s (README, "The network"):
#
#   hallnav dataset generate --map deploy/maps/default.yaml --n 6000 --seed 0 --pedestrians-share 0.6 \
#       --out data/train --workers 2
#   hallnav train --data data/train --config deploy/config/train-cpu-fast.yaml --map deploy/maps/default.yaml \
#       --run runs/cpu-fast --out models/default.pt --fp16
#
# train-cpu.yaml (fp32, batch 32, 3,750 steps) plus: bfloat16 tails and frozen depthwise kernels,
# which halve a phase-2 step, and batch 16, which halves it again, so the time buys ~14,000 steps
# of 16 instead of 3,750 of 32 (the tails are under-trained; more smaller steps beat fewer larger
# ones). The round-robin gives driveable 4 turns per cycle, goal 3, localisation 2 and
# intersection (at 0 % error long before the end) 1. A mirrored copy of every frame gives
# driveable, goal and intersection more distinct views (goal fit its training frames far better
# than held-out ones). Held out: driveable 0.90 -> 0.78 %, goal 2.29 -> 2.07 % against the
# config before these two (3 driveable turns, no mirror).
base: train-cpu.yaml            # everything not set here is as there
autocast: auto                  # phase-2 tails in bfloat16 where the CPU has AMX or AVX512-BF16, else fp32
train_depthwise: false          # depthwise kernels stay ImageNet: their CPU weight gradient is the slowest op
batch_size: 16                  # at equal time, 2x the steps of 32 did better on every task (1,400 vs 2,800 steps)
copies_flip: 1                  # + a mirrored copy (driveable, intersection, goal)
task_weights: {hallway: 2, driveable: 4, goal: 3}   # cycle h d i g h d g d g d: 1,395 cycles
finetune_steps: 13950           # cosine cycles 450+900+1800+3600+7200 (ends at a trough)
restart_steps: 450
ema_decay: 0.999                # ships the weight average: no gain at a trough, a safe stop if the budget cuts in
eval_every: 1800
time_budget_min: 60             # the issue's bound (caching included); a stop mid-cycle ships the weight average
