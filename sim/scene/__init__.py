"""Scenes: config (schema), terrain (height grid), scene (target, objects, meshes)."""

from sim.config.paths import SCENE_DIR
from sim.scene.config import SceneConfig
from sim.scene.scene import Scene, load_scene, resolve_scene_path
from sim.scene.terrain import MeshData, Terrain

__all__ = ["SCENE_DIR", "MeshData", "Scene", "SceneConfig", "Terrain", "load_scene", "resolve_scene_path"]
