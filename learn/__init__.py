"""Learning: datasets and the sim/real mixture (data/), the graph-network world model (model/),
training, evaluation and sweeps. Depends on crosshand.core.io and robots only."""
