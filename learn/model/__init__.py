"""The world model in two layers: a pure graph network (graph_net) and the particle wrapper
(particle_model) that builds graphs from radius neighbourhoods, features, normalisation and
integration. Neighbour search (neighbors) and FPS clusters (clusters) are shared helpers."""
from crosshand.learn.model.batch import ParticleBatch
from crosshand.learn.model.graph_net import Graph, GraphNetConfig, Hierarchy, PropagationNetwork
from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig, feature_spec

__all__ = ["ParticleBatch", "Graph", "GraphNetConfig", "Hierarchy", "PropagationNetwork",
           "ParticleWorldModel", "WorldModelConfig", "feature_spec"]
