# Faster CPU training (2 cores with bf16 units; about 51 min from a fresh dataset: 9.5 min
# caching, then 41.5 min measured for the rest):
#
#   hallnav dataset generate --map deploy/maps/default.yaml --n 6000 --seed 0 --pedestrians-share 0.6 \
#       --out data/train --workers 2
#   hallnav train --data data/train --config deploy/config/train-cpu-fast.yaml --map deploy/maps/default.yaml \
#       --run runs/cpu-fast --out runs/cpu-fast/default-fp16.pt --fp16
#
# train-cpu.yaml (the shipped model's: fp32, batch 32, 3,750 steps) plus three things:
# bfloat16 tails and frozen depthwise kernels, which halve a phase-2 step, and batch 16, which
# halves it again, so the same time buys 15,500 steps of 16 instead of 3,750 of 32. The tails
# are under-trained, and more smaller steps beat fewer larger ones.
#
# Its model (6bbf9de46cfe) has lower held-out errors than the shipped one on every task
# (0.37 / 0.97 / 0.00 / 2.23 % against 1.10 / 1.46 / 0.00 / 3.16 %) and passes eval-routes
# acceptance (20/20 and 19/20, with control.blocked_progress_m). It is not shipped: in 5
# demo runs it hit a person once and twice took a detour back to the start after the
# library leg's chair; the shipped model has not since the chair fixes (README).
base: train-cpu.yaml            # everything not set here is as there
autocast: bf16                  # phase-2 tails in bfloat16 on this CPU's AMX units (fp32 weights and heads)
train_depthwise: false          # depthwise kernels stay ImageNet: their CPU weight gradient is the slowest op
batch_size: 16                  # at equal time, 2x the steps of 32 did better on every task (1,400 vs 2,800 steps)
finetune_steps: 15500           # 3,875 steps per task; cosine cycles 500+1000+2000+4000+8000 (ends at a trough)
restart_steps: 500
eval_every: 1500
