# The paper's Elman network (section 2.4): 12 hidden/context units, tanh, trained online.
_target_: selfdev_torch.predictors.Elman
_partial_: true       # the agent fills in agents, in/out dims, random stream and device
hidden: 12            # hidden/context units (the paper's 12)
                      # light_stability, seeds 5000-12000 x 8 agents, 1500 steps: 24 units tracked at
                      # least 7 of 8 in every population (62/64), 12 in 7 of 8 populations (59/64);
                      # docs/comparison/online_training.md "Per population"
bptt: 1               # truncated-BPTT window k; 1 is the paper's training (context as an input)
# Online training (selfdev_torch/predictors/neural.py; README "Neural predictors" gives the
# measurements behind each value, and how to switch them off for the paper's plain training:
# one SGD step per pair on raw values).
lr: 0.01              # learning rate of the default optimizer, Adam (light_stability, elman, 8 agents,
                      # no clipped candidates: 0.003 tracked 3/8, 0.01 0/8, 0.03 0/8; the values below too)
optimizer: null       # null: Adam at lr; or a torch.optim partial, e.g. {_target_: torch.optim.SGD, _partial_: true, lr: 0.1}
standardise: true     # targets by their running mean and std, per agent and feature (the reward varies
                      # by ~0.04 over the grid around 0.99, below raw online SGD's noise); inputs by:
inputs: range         # range: their known [0, 1] range, (x - 0.5) * sqrt(12); running: their running
                      # moments, which shrink when the agent repeats a command and blow up the
                      # candidates' small differences. light_stability, seeds 5000 and 6000 x 8
                      # agents, tracked with running / range: gru 6/16 / 14/16, elman 8/16 / 10/16,
                      # an mlp(12) Πmotiv 4/8 / 7/8 (docs/comparison/online_training.md)
moments_window: 100   # 0: the running moments weigh all pairs seen alike; n: past n pairs, moving moments
                      # of rate 1/n (the target scale follows the recent stream). elman, light_stability,
                      # seeds 5000-8000 x 8 agents: 100 tracked 30/32, 300 22/32, 0 (all pairs) 16/32
std_floor: 1.0e-3     # the smallest standard deviation the moments scale by. A head held still makes its σ
                      # targets constant, their std falls to the floor, and a 1-degree move's change (~0.005)
                      # then weighs change/floor standard units: 50 with 1e-4 (one pair outweighs a replay
                      # batch), 5 with 1e-3. head_stability, seeds 5000-12000 x 8 agents, 1500 steps, stops
                      # near the start: 1e-3 8,7,6,8,6,7,5,7 = 54/64, 1e-4 (before) 7,5,4,5,4,7,5,7 = 44/64
                      # (prototype 46/64); 1e-2 0/8 (seed 9000). light_stability, seeds 5000-12000:
                      # 8,7,7,8,8,8,8,8 = 62/64 tracked, as with 1e-4; the gru 63/64. predictability,
                      # seeds 5000-8000: 31/32 at most 20% at a limit, 24/32 both sides (5000, 6000 with
                      # 1e-4: 15/16 and 11/16, with 1e-3 16/16 and 13/16)
                      # (docs/comparison/online_training.md "head_stability: the moments' floor")
weight_decay: 0.0     # AdamW's decoupled decay (0: Adam); elman, seed 5000: 0.01 tracked 5/8, 0.1 0/8
betas: [0.9, 0.999]   # the default optimizer's decay rates of its running mean and square of gradients
                      # (elman, seeds 5000: [0.9, 0.99] tracked 4/8, as the default)
eps: 1.0e-08          # the default optimizer's term added to the root of the running square (0.001: 3/8)
clip: 0.0             # largest norm of one agent's gradient in a step, each agent's own (0: no clipping;
                      # 1.0 tracked 2/8, 0.1 0/8: with Adam it only shrinks the steps on large errors)
context: kept         # kept: the recurrent state after a pair, as computed before the step's updates;
                      # refreshed: computed again after them, so the candidates see a context from the
                      # weights that read it (seeds 5000 and 6000: 9/16, kept 10/16)
replay: 500           # pairs kept (with their recurrent state) for replay; 0: none (200 tracked 0/8)
replay_updates: 8     # extra optimizer steps per learned pair, each on replay_batch kept pairs (16: 0/8,
                      # and twice the time); on a prototype agent's stream the Elman's argmax regret
                      # falls from 0.019 (plain training) to 0.0022 (prototype 0.0020)
replay_batch: 64      # pairs per extra step, drawn from the agent's own random stream
warmup: 300           # pairs learned before predictions are used: until then all candidates tie.
                      # 50/100/500 tracked 2/8, 4/8, 1/8; with 100, 6/8 head_stability heads end at a
                      # limit (300: 2/8). Numbers: docs/comparison/online_training.md
