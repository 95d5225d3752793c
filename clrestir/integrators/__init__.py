"""Integrators: host code that launches each integrator's passes over a scene on the
device (``clrestir.scene_data.SceneData``). ``path``: the path-tracing reference."""
