"""Glue between a scene and the renderer: its camera, its colliders as the environment."""
from __future__ import annotations

from .camera import Camera
from .settings import Environment, RenderSettings


def camera_for(scene, width: int = 640, height: int = 360) -> Camera:
    c = scene.camera
    return Camera(eye=c.eye, look_at=c.look_at, up=c.up, fov_y_deg=c.fov_y_deg, width=width, height=height)


def tank_walls(scene, thickness: float = 0.02, height: float | None = None) -> list:
    """The domain's vertical walls as thin boxes just outside it, except those between the eye and
    the fluid (the eye is on their outer side), so the tank is seen from inside."""
    lo, hi = scene.domain.min, scene.domain.max
    top = hi[1] if height is None else lo[1] + height
    eye = scene.camera.eye
    walls = []
    for a in (0, 2):
        for side, plane in ((-1, lo[a]), (1, hi[a])):
            if (eye[a] - plane) * side > 0:      # eye outside this wall: leave it open
                continue
            bmin, bmax = list(lo), list(hi)
            bmin[1], bmax[1] = lo[1], top
            if side < 0:
                bmin[a], bmax[a] = plane - thickness, plane
            else:
                bmin[a], bmax[a] = plane, plane + thickness
            walls.append((tuple(bmin), tuple(bmax)))
    return walls


def environment_for(scene, walls: bool = True, container: bool = False) -> Environment:
    """The scene's floor, colliders and (``walls``) tank walls; ``container``: the domain as the
    liquid's container (splats clipped to it, its faces solid for the anisotropy)."""
    boxes = [(tuple(c.min), tuple(c.max)) for c in scene.colliders if c.type == "box"]
    if walls:
        h = min(scene.domain.max[1] - scene.domain.min[1], 0.6 * (scene.domain.max[1] - scene.domain.min[1]) + 0.3)
        boxes += tank_walls(scene, height=h)
    return Environment(floor_y=scene.domain.min[1], boxes=boxes,
                       container=(tuple(scene.domain.min), tuple(scene.domain.max)) if container else None)


def renderer_for(scene, mode: str = "shaded", stereo: bool = False, width: int = 640, height: int = 360,
                 n_levels: int = 4, share_buffers: bool = True, container: bool | None = None, **settings):
    """A :class:`Renderer` looking at ``scene`` through its camera. ``container``: clip the liquid
    to the scene's domain (default: on the anisotropic path only, so that the isotropic path and
    the saliency G-buffer, which the simulation reads, stay as they were); the anisotropic path
    also treats walls in front of the liquid as occluders in the filter (``filter_occluders``)."""
    from .renderer import Renderer
    if settings.get("anisotropic") and container is not False:
        settings.setdefault("filter_occluders", True)
    rs = RenderSettings(mode=mode, stereo=stereo, n_levels=n_levels, **settings)
    env = environment_for(scene, container=rs.anisotropic if container is None else container)
    return Renderer(camera_for(scene, width, height), rs, env, share_buffers=share_buffers)


def render_state(renderer, state: dict, gaze=None):
    """Render a particle state dict (x, r, level) to an RGB uint8 image."""
    return renderer.render(state["x"], state["r"], level=state.get("level"), gaze=gaze)
