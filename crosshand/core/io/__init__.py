"""The HDF5 episode schema (h5py + numpy only), shared by sim, real and learn: one episode per file.

    from crosshand.core.io import Episode, EpisodeMeta, write_episode, read_episode, EpisodeFile
    write_episode(episode_path(root, "allegro", "push", 7), ep)      # atomic
    with EpisodeFile(path) as f:
        window = f.read(slice(t, t + 2))                              # lazy, by frames

The layout is documented in docs/h5_schema.md and stated in code in crosshand/core/io/schema.py.
"""
from crosshand.core.io.episode import Episode, EpisodeMeta, frame_window
from crosshand.core.io.labels import Hidden, find_hidden, labels_path, read_labels, split_hidden, write_labels
from crosshand.core.io.layout import (CompletedEpisodes, code_version, completed_episodes, episode_path, list_episodes,
                           parse_episode_path)
from crosshand.core.io.reader import EpisodeFile, read_episode, validate_episode
from crosshand.core.io.schema import DATASETS, SCHEMA_NAME, SCHEMA_VERSION
from crosshand.core.io.synthetic import synthetic_episode
from crosshand.core.io.validate import EpisodeInfo
from crosshand.core.io.writer import write_episode

__all__ = [
    "Episode", "EpisodeMeta", "EpisodeFile", "EpisodeInfo", "CompletedEpisodes", "Hidden",
    "write_episode", "read_episode", "validate_episode", "list_episodes", "episode_path", "parse_episode_path",
    "completed_episodes", "code_version", "write_labels", "read_labels", "labels_path", "split_hidden",
    "find_hidden", "frame_window", "synthetic_episode", "DATASETS", "SCHEMA_NAME", "SCHEMA_VERSION",
]
