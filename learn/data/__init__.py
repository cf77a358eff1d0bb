"""Episodes, training windows, the sim/real mixture and normalisation statistics."""
from crosshand.learn.data.episodes import Episode, expand_paths, load_episode
from crosshand.learn.data.mixture import DataConfig, Mixture, MixtureSampler, SourceConfig, source_probabilities
from crosshand.learn.data.windows import Sample, SampleOptions, WindowSet, collate

__all__ = ["Episode", "expand_paths", "load_episode", "DataConfig", "Mixture", "MixtureSampler", "SourceConfig",
           "source_probabilities", "Sample", "SampleOptions", "WindowSet", "collate"]
