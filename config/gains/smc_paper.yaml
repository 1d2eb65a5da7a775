# The paper's SMC gains (Zhou et al. 2026, Sec. 6.3: Gamma = Xi = I, Phi = 0.1 I), which are
# also the base config's. Use with --controller smc.
/**/controller:
  ros__parameters:
    gains:
      smc_gamma: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      smc_xi: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      smc_phi: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
