# selfdev_torch: the root config. Every group mirrors a part of the architecture
# (docs/architecture.md, "Configuration").
defaults:
  - _self_
  - env: sinusoidal_light           # the world: the paper's simulated light (section 3.1)
  - motivation: all                 # variables, reward functions and weights α (section 2.3)
  - actuation: grid                 # generate / anticipate / evaluate / select (section 2.5)
  - predictor: prototype            # Πm, Πs and Πmotiv (section 2.4); `predictor.k=5` sets all three
  - predictor@predictors.m: null    # a device set alone overrides `predictor` for it:
  - predictor@predictors.s: null    #   predictor@predictors.s=elman predictors.s.hidden=24
  - predictor@predictors.motiv: null
  - experiment: null                # a preset reproducing figures of the paper (last: it wins)
  - override hydra/job_logging: none  # the app logs to TensorBoard; no log file
  - override hydra/hydra_logging: none

name: default        # names the run folder: outputs/<name>/<date_time>
steps: 1000          # time steps t of the run
agents: 1            # independent agents A; agent i is seeded with seed + i (docs/architecture.md)
seed: 0              # seed of agent 0
device: cpu          # cpu, cuda or cuda:<index>
compile: auto        # auto/true: the fast step where the run's parts allow it (selfdev_torch/fast; else the
                     # run is eager and metrics.json's `step` says why); false: the eager step, the reference.
                     # true also compiles the neural step (torch.compile; README "Speed"). auto compiles it
                     # for one agent and 20,000 steps or more, and for 256 Elman or MLP agents or more (64
                     # with the default training's replay updates) and 10,000 steps or more (fast/dispatch.py). Measured (Elman, N=25, T=5, one agent, load
                     # about 1.3, scripts/benchmark.py, 300 steps), with the choice and the learn's
                     # bookkeeping in the graphs: default training 495 against 144 steps/s uncompiled (4.9 ms
                     # a step saved), compiling 70 s with an empty cache (14,000 steps repay it), 5.4 s from
                     # it; plain training 930 against 528 (0.8 ms), 18 s empty (22,000 steps), 1.2 s from it.
                     # 1,024 agents, threads=2, quiet machine (load 0.9, docs/speed.md "Two threads for the
                     # compiled lanes"): compiled 26,491 against 13,703 agent-steps/s uncompiled with the
                     # plain training (36 ms a step saved), 3,159 against 2,168 with the default (148 ms);
                     # compiling both thread counts with an empty cache took 371 s (plain) and 588 s
                     # (default) at load 4, so 10,000 steps repay the plain training's (4,000 the
                     # default's). With one thread the compiled step was not slower (2026-12-22, load
                     # 0.7: 21,973 against 14,100 plain, 2,026 against 1,887 default, the uncompiled on
                     # 2 threads). 256 agents (2026-12-22, after the lanes' kernels were trimmed, threads=2,
                     # one core taken by another job, load 2, 60 steps): compiled 46,392 against 10,235
                     # plain (20 ms a step saved), 3,437 against 1,952 default (57 ms); compiling with an
                     # empty cache 183 s and 395 s, repaid within 9,400 and 6,900 steps. 64 agents: 29,421
                     # against 8,609 plain, 189 s to compile: 36,000 steps to repay, so not compiled; 4,365
                     # against 1,697 default (23 ms), 180 s to compile (2026-12-22, load 0.2-1): 7,800 steps.
                     # GRU or LSTM populations have no lanes, and
                     # their scalar choice graph (as the Elman's before lanes: 583 against 273 ms a step
                     # uncompiled at 1,024 agents, docs/speed.md) is slower compiled. Those stay on the exact uncompiled fast step, bit for bit the eager one
threads: 1           # torch CPU threads, a ceiling: the loop uses one while more would be slower (README
                     # "Speed"); the per-step tensors are small, so 1 is fastest up to a few hundred agents
                     # (null: torch's default); a compiled GRU or LSTM run uses one (fast/neural.py threads_of)

log:
  flush_every: 100   # steps between NaN checks / TensorBoard flushes / rows written to the run folder

checkpoint:
  every: 1000        # steps between checkpoints (0: only at the end); costs under 0.5% of run time
                     # (measured: 12-60 ms per checkpoint, 1-256 agents); README "Interrupted runs"

resume: null         # resume=DIR continues the run in DIR from its checkpoint (steps=N extends it)
overwrite: false     # true: a run into a folder holding a run replaces that run wholly

hydra:
  run:
    dir: outputs/${name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:  # `-m`: a job's folder is named by its number and its overrides (hydra ones left out)
    dir: multirun/${name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  callbacks:
    sweep_outputs:   # prints the sweep folder when a multirun ends
      _target_: selfdev_torch.cli.SweepOutputs
  job:
    name: selfdev_run
    chdir: false
  help:
    app_name: selfdev-run
    header: |
      selfdev-run: self-developing agents driven by predictability, familiarity and stability
      (Kaplan & Oudeyer, "Motivational principles for visual know-how development").

        selfdev-run experiment=light_stability agents=8     # a preset: the head tracks the light
        selfdev-run predictor=elman predictor@predictors.motiv=prototype
        selfdev-run -m seed=0,1,2 hydra/launcher=joblib     # a sweep
        selfdev-run --cfg job                               # the composed config

      Outputs go to outputs/<name>/<date_time>/: trajectory.npz, metrics.json, tb/ (TensorBoard).
      A wrong value ends with one line naming the key; see README.md.
