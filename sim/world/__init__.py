"""The simulated world: seeded procedural scenes and a fast ground-truth renderer."""

from .primitives import Box, Cylinder, Material, Sphere
from .render import RenderOutput, render
from .scene import Scene
from .scenes import SPLITS, check_split, get_scene, restyle, scene_names

__all__ = ["Box", "Cylinder", "Material", "Sphere", "RenderOutput", "render", "Scene", "SPLITS",
           "check_split", "get_scene", "restyle", "scene_names"]
