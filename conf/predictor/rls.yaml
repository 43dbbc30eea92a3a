# Linear predictor trained by recursive least squares: the exact online least-squares solution.
_target_: selfdev_torch.predictors.RLS
_partial_: true
forgetting: 0.99      # lambda in (0, 1]: weight of past pairs decays as lambda^age (memory ~100 steps)
delta: 0.01           # initial ridge regularisation (P = I / delta)
