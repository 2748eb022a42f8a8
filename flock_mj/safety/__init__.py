"""Safety filters on the observation: the braking-distance barrier filter and its parts."""
