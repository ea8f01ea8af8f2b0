# CPU training configuration (2 cores, < 60 min from a fresh dataset); the shipped model is from
# train-cpu-fast.yaml, which is this plus faster steps (see there).
#
#   hallnav dataset generate --map deploy/maps/default.yaml --n 6000 --seed 0 --pedestrians-share 0.6 \
#       --out data/train --workers 2
#   hallnav train --data data/train --config deploy/config/train-cpu.yaml --map deploy/maps/default.yaml \
#       --run runs/cpu --out models/default.pt --fp16
#
# --seed 0 is the world the demo and `hallnav sim` build (the sim's --seed also picks the
# building's look); test on new poses in that same world with
#   hallnav dataset generate-test --n 600 --seed 9001 --out data/test
#
# Paper A's schedule with one CPU concession: in phase 2 only the tail of each
# backbone is unfrozen -- backbone A (localisation, intersection, goal) from
# block 15 (the last stage and the head convolution), backbone B (driveable, the
# safety-critical task) from block 11 (the last two stages). The frozen early
# stages are the same ImageNet layers in both backbones, so their output is
# computed once per image and augmented copy (ONNX Runtime) and cached at both
# depths; training then runs only the unfrozen tails. On a GPU use
# train_from_block: 0 and no driveable_from_block (the paper).
# The goal head and optimizer settings of the shipped model (README, "The network": with
# slope 0.01 the goal head clips x, and one shared AdamW makes goal steps ~25x too small).
arch: hallnet-lite0-gs03        # goal head LeakyReLUs at slope 0.3 instead of 0.01
task_optimizers: per_task       # each task its own AdamW state in phase 2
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
finetune_steps: 3750      # phase 2: 937 steps per task; cosine cycles 250+500+1000+2000 (ends at a trough)
restart_steps: 250
train_from_block: 15
driveable_from_block: 11  # a driveable step costs ~2.2 s (A's steps ~0.55 s) at batch 32 on 2 cores
copies_photo: 1           # brightness/noise copy (all tasks)
copies_geo: 1             # + geometric distortion (localisation and goal only)
checkpoint_every: 100
eval_every: 300
time_budget_min: 57       # phase 2 stops here whatever the step (counted from the start, caching included)
augment:
  brightness: 0.35
  offset: 20
  noise_sigma: 8
  rotate_deg: 4
  scale: 0.08
  shift: 0.05
  perspective: 0.04
