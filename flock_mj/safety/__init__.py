"""Safety filters on the observation: the braking-distance barrier (`safety.barrier`) and the
flockmate decoder it and ORCA share (`safety.flockmates`). Above env, below agent and baselines:
training shields its exploration with it and every controller can be wrapped in it."""
