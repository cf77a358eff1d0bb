"""Real robots: perception, drivers (vendor SDKs as optional extras), safety, deployment. Writes the crosshand.core.io schema."""
