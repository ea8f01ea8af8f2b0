# Faster CPU training (2 cores with bf16 units, 42 min from a fresh dataset): train-cpu.yaml
# plus bfloat16 tails and frozen depthwise kernels, which halve a phase-2 step (0.31 s
# instead of 0.69 s), spent on 6,200 steps instead of 3,750.
#
#   hallnav train --data data/train --config deploy/config/train-cpu-fast.yaml --map deploy/maps/default.yaml \
#       --run runs/cpu-fast --out runs/cpu-fast/default-fp16.pt --fp16
#
# Its model (9e1ac9765e1d) has lower held-out errors than the shipped one on every task
# (0.37 / 1.20 / 0.00 / 2.78 % against 1.10 / 1.46 / 0.00 / 3.16 %), but it is not shipped:
# in `hallnav edge eval-routes --seed 1` it let one person pass 0.087 m off without a stop
# (README, "The network"). The edge's obstacle handling was tuned with the shipped network;
# that has to be redone for this one first.
base: train-cpu.yaml            # everything not set here is as there
autocast: bf16                  # phase-2 tails in bfloat16 on this CPU's AMX units (fp32 weights and heads)
train_depthwise: false          # depthwise kernels stay ImageNet: their CPU weight gradient is the slowest op
finetune_steps: 6200            # 1550 steps per task; cosine cycles 200+400+800+1600+3200 (ends at a trough)
restart_steps: 200
eval_every: 400
