# Faster CPU training (2 cores with bf16 units, 42 min from a fresh dataset): train-cpu.yaml
# plus bfloat16 tails and frozen depthwise kernels, which halve a phase-2 step (0.31 s
# instead of 0.69 s), spent on 6,200 steps instead of 3,750.
#
#   hallnav train --data data/train --config deploy/config/train-cpu-fast.yaml --map deploy/maps/default.yaml \
#       --run runs/cpu-fast --out runs/cpu-fast/default-fp16.pt --fp16
#
# Its model (9e1ac9765e1d) has lower held-out errors than the shipped one on every task
# (0.37 / 1.20 / 0.00 / 2.78 % against 1.10 / 1.46 / 0.00 / 3.16 %), but it is not shipped:
# in `./run demo` it hit a chair in hallway 1, and in `hallnav edge eval-routes` it let one
# person pass 0.087 m off (README, "The network"). The edge's obstacle handling was tuned
# with the shipped network; that has to be redone for this one first.
# Everything else is as in train-cpu.yaml (see its comments).
arch: hallnet-lite0-gs03        # goal head LeakyReLUs at slope 0.3 instead of 0.01
task_optimizers: per_task       # each task its own AdamW state in phase 2
autocast: bf16                  # phase-2 tails in bfloat16 on this CPU's AMX units (fp32 weights and heads)
train_depthwise: false          # depthwise kernels stay ImageNet: their CPU weight gradient is the slowest op
seed: 0
device: auto
threads: 2
val_fraction: 0.1
batch_size: 32
lr: 0.003                 # paper A
weight_decay: 0.01
backbone_lr_scale: 0.1    # heads at 3e-3 (paper); the unfrozen ImageNet layers at 3e-4 (3e-3 wrecked them)
freeze_bn: true           # unfrozen BatchNorms keep their running statistics
head_epochs: 3            # phase 1 on cached pooled features; the heads settle within 2 epochs
head_restart_epochs: 3
finetune_steps: 6200      # phase 2: 1550 steps per task; cosine cycles 200+400+800+1600+3200 (ends at a trough)
restart_steps: 200
train_from_block: 15
driveable_from_block: 11  # a driveable step costs ~0.9 s (A's steps ~0.17 s) at batch 32 on 2 cores, bf16
copies_photo: 1           # brightness/noise copy (all tasks)
copies_geo: 1             # + geometric distortion (localisation and goal only)
checkpoint_every: 100
eval_every: 400
time_budget_min: 57       # phase 2 stops here whatever the step (counted from the start, caching included)
augment:
  brightness: 0.35
  offset: 20
  noise_sigma: 8
  rotate_deg: 4
  scale: 0.08
  shift: 0.05
  perspective: 0.04
