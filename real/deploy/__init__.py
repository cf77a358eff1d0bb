"""Deployment: `crosshand deploy --config configs/real/<preset>.yaml` (perceive -> plan -> safety ->
execute -> record). config.py: the typed config; targets.py: target point clouds; loop.py: the loop."""
