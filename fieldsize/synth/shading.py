"""Colour of what a camera sees: albedo per object kind, Lambertian light with a Blinn-Phong highlight.

Albedos are display RGB in 0..1 and light scales them directly; that is not radiometry, but it keeps
the colours a detector sees where the palette puts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fieldsize.synth.objects import Backdrop, Fruit, Leaf, SceneObject, Stem
from fieldsize.synth.raycast import View


@dataclass(frozen=True, eq=False)
class Lighting:
    direction_world: np.ndarray  # unit vector from a surface towards the light
    ambient: float
    diffuse: float
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def to_dict(self) -> dict[str, object]:
        return {
            "direction_world": self.direction_world.tolist(),
            "ambient": self.ambient,
            "diffuse": self.diffuse,
            "colour": list(self.colour),
        }


@dataclass(frozen=True)
class Finish:
    """How a surface reflects: highlight strength and sharpness, and whether light passes through it."""

    specular: float
    shininess: float
    translucency: float = 0.0


FINISH = {
    "fruit": Finish(specular=0.55, shininess=40.0),
    "leaf": Finish(specular=0.06, shininess=12.0, translucency=0.35),
    "stem": Finish(specular=0.05, shininess=8.0),
    "backdrop": Finish(specular=0.0, shininess=1.0),
}
_SEPAL = np.array([0.20, 0.33, 0.10])
_MIDRIB = np.array([0.58, 0.72, 0.38])


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def fruit_skin(fruit: Fruit, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At camera-frame points on a fruit: the blush's share of the skin colour (0-1), the texture waves,
    and which points lie on the sepals."""
    s = fruit.surface_direction_world(p)
    waves = np.sin(s @ fruit.waves[:, :3].T + fruit.waves[:, 3]).sum(axis=1) / np.sqrt(len(fruit.waves))
    mix = np.zeros(len(s))
    if fruit.blush_amount > 0:
        mix = _sigmoid(5.0 * (s @ fruit.blush_direction - 1.0 + 2.0 * fruit.blush_amount) + 1.5 * waves)
    up = -s[:, 1]  # world y points down
    azimuth = np.arctan2(s[:, 2], s[:, 0])
    return mix, waves, up > 0.95 - 0.06 * np.cos(5.0 * azimuth)


def fruit_albedo(fruit: Fruit, p: np.ndarray) -> np.ndarray:
    mix, waves, sepals = fruit_skin(fruit, p)
    albedo = np.broadcast_to(np.asarray(fruit.albedo), (len(p), 3)).copy()
    albedo += mix[:, None] * (np.asarray(fruit.blush) - albedo)
    albedo *= (1.0 + 0.05 * waves)[:, None]
    albedo[sepals] = _SEPAL
    return albedo


def leaf_albedo(leaf: Leaf, p: np.ndarray, seen_from_back: np.ndarray) -> np.ndarray:
    q = p - leaf.center
    s1 = q @ leaf.axis1 / leaf.half_length
    s2 = q @ leaf.axis2 / leaf.half_width
    midrib = np.exp(-((s2 / 0.06) ** 2))
    veins = np.exp(-(((s1 * 5.0 + np.abs(s2) * 2.5) % 1.0 - 0.5) ** 2) / 0.004) * (np.abs(s2) < 0.9)
    mottle = 0.06 * np.sin(11.0 * s1 + 3.0 * s2 + leaf.lobe_phase) * np.sin(7.0 * s2 - 5.0 * s1)
    albedo = np.broadcast_to(np.asarray(leaf.albedo), p.shape) * (1.0 + mottle + 0.12 * veins)[:, None]
    albedo = albedo + (0.4 * midrib)[:, None] * (_MIDRIB - albedo)
    return np.where(seen_from_back[:, None], 0.75 * albedo + 0.08, albedo)


def albedo(obj: SceneObject, p: np.ndarray, seen_from_back: np.ndarray) -> np.ndarray:
    if isinstance(obj, Fruit):
        return fruit_albedo(obj, p)
    if isinstance(obj, Leaf):
        return leaf_albedo(obj, p, seen_from_back)
    if isinstance(obj, Stem):
        along = (p - obj.start) @ (obj.end - obj.start) / float(np.sum((obj.end - obj.start) ** 2))
        return np.asarray(obj.albedo) * (1.0 + 0.08 * np.sin(40.0 * along))[:, None]
    raise TypeError(f"no albedo for {type(obj).__name__}")


def _light_terms(n: np.ndarray, p: np.ndarray, light: np.ndarray, finish: Finish) -> tuple[np.ndarray, np.ndarray]:
    """(diffuse, specular) with normals already facing the camera."""
    view = -p / np.linalg.norm(p, axis=1, keepdims=True)
    ndl = n @ light
    diffuse = np.clip(ndl, 0.0, None) + finish.translucency * np.clip(-ndl, 0.0, None)
    half = view + light
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    specular = np.where(ndl > 0, np.clip(np.sum(n * half, axis=1), 0.0, 1.0) ** finish.shininess, 0.0)
    return diffuse, specular


def _facing(obj: SceneObject, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals turned towards the camera, and where that needed a flip (the back of a leaf)."""
    n = np.array(obj.normal(p), dtype=np.float64)
    back = np.sum(n * p, axis=1) > 0
    n[back] *= -1.0
    return n, back


def shade(view: View, lighting: Lighting, world_to_camera: np.ndarray) -> np.ndarray:
    """The colour image (H, W, 3) float32 in 0..1 (before any camera effects)."""
    light = world_to_camera @ lighting.direction_world
    colour = np.asarray(lighting.colour)
    image = np.zeros((view.intrinsics.height, view.intrinsics.width, 3), np.float32)
    for index, obj in view.objects.items():
        if isinstance(obj, Backdrop):
            _shade_backdrop(view, index, obj, light, lighting, image)
            continue
        hit = view.hits(index)
        if hit is None:
            continue
        roi, mask, p = hit
        n, back = _facing(obj, p)
        finish = FINISH[obj.kind]
        diffuse, specular = _light_terms(n, p, light, finish)
        rgb = albedo(obj, p, back) * (lighting.ambient + lighting.diffuse * diffuse)[:, None]
        rgb = (rgb + (finish.specular * specular)[:, None]) * colour
        image[roi][mask] = rgb
    return image


def _shade_backdrop(view: View, index: int, obj: Backdrop, light: np.ndarray, lighting: Lighting,
                    image: np.ndarray) -> None:
    roi = view.rois.get(index)  # the whole image, or a plate's block
    if roi is None:
        return
    mask = view.ids[roi] == index
    x, y = view.rays.grid(*roi)
    z = np.where(mask, view.z[roi], 0.0).astype(np.float32)
    plane_coordinates = []
    for axis in (obj.axis1, obj.axis2):  # (p - point) . axis with p = z (x, y, 1)
        along_ray = (axis[0] * x + axis[1] * y + axis[2]).astype(np.float32)
        plane_coordinates.append(z * along_ray - np.float32(obj.point @ axis))
    tex = obj.texture.sample(*plane_coordinates)
    lambert = lighting.ambient + lighting.diffuse * max(float(-obj.normal_vector @ light), 0.0)
    np.copyto(image[roi], tex * (lambert * np.asarray(lighting.colour, np.float32)), where=mask[..., None])


def specular_map(view: View, lighting: Lighting, world_to_camera: np.ndarray) -> np.ndarray:
    """The bare highlight term (0..1) on fruit skin as this camera sees it, 0 elsewhere."""
    light = world_to_camera @ lighting.direction_world
    out = np.zeros(view.z.shape, np.float32)
    for index, obj in view.objects.items():
        if not isinstance(obj, Fruit):
            continue
        hit = view.hits(index)
        if hit is None:
            continue
        roi, mask, p = hit
        n, _ = _facing(obj, p)
        _, specular = _light_terms(n, p, light, FINISH["fruit"])
        out[roi][mask] = specular
    return out
