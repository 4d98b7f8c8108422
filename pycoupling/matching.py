"""Matched collision parameters: Walton's rule fitted to LIGGGHTS' impacts.

A scene with ``edmd.match = "NAME"`` runs the event-driven engine with the
(r, mu, beta0) stored in the shipped file pycoupling/matches/NAME.toml in
place of the [grains] coefficients.  Each file records the command that
made it (``pycoupling collide ... --fit walton``), the fit's quality, and the
settings it was fitted for ([source]: the LIGGGHTS contact and the grains'
coefficients that LIGGGHTS used); a scene whose settings differ is refused
(SceneError) rather than silently given a match made for other grains.  A
file may also hold the reverse mapping ([reverse]: the LIGGGHTS settings
closest to Walton's rule with the source's coefficients), for the record.
"""
from __future__ import annotations

import tomllib
from importlib import resources

from .scene import Scene, SceneError

#: the source settings a match was fitted for, as dotted scene keys
SOURCE_KEYS = ("grains.restitution", "grains.friction", "liggghts.contact_model",
               "liggghts.t_contact", "liggghts.timestep_fraction",
               "liggghts.contact_velocity", "liggghts.poisson_ratio")


def load_match(name: str) -> dict:
    """The parsed file pycoupling/matches/NAME.toml."""
    path = resources.files("pycoupling.matches").joinpath(f"{name}.toml")
    if not path.is_file():
        raise SceneError(f"edmd.match = {name!r} has no shipped file pycoupling/matches/"
                         f"{name}.toml")
    return tomllib.loads(path.read_text())


def scene_value(scene: Scene, dotted: str):
    table, key = dotted.split(".")
    return getattr(getattr(scene, table), key)


def check_source(scene: Scene, match: dict, name: str) -> None:
    """SceneError unless the scene has the settings the match was fitted for
    (the event-driven grains must be spheres, q = 2/5, as LIGGGHTS' are: in 3D
    they are, whatever grains.mass_model says)."""
    if scene.grains.mass_model != "sphere" and not scene.is_3d:
        raise SceneError(f"grains.mass_model = {scene.grains.mass_model!r} is not allowed with "
                         f"edmd.match = {name!r}: 'sphere' (the match reproduces LIGGGHTS' "
                         "spheres, q = 2/5)")
    source = match["source"]
    for key in SOURCE_KEYS:
        value = scene_value(scene, key)
        if value != source[key]:
            raise SceneError(f"{key} = {value!r} is not allowed with edmd.match = {name!r}: "
                             f"the match was fitted for {source[key]!r}; make one for these "
                             f"settings with: {match['command_template']}")


def match_record(scene: Scene) -> dict | None:
    """What edmd.match puts in place of [grains] (for summaries), or None."""
    name = scene.edmd.match
    if name == "none":
        return None
    match = load_match(name)
    check_source(scene, match, name)
    walton = match["walton"]
    return {"name": name, "restitution": walton["restitution"], "friction": walton["friction"],
            "beta0": walton["beta0"], "rms_beta": walton["rms_beta"],
            "command": match["command"], "file": f"pycoupling/matches/{name}.toml"}


def apply_match(scene: Scene) -> Scene:
    """The scene that the event-driven engine runs: [grains] restitution,
    friction and beta0 from the match (and edmd.match = 'none', resolved;
    with frictional contacts, edmd.static_friction keeps the scene's
    grains.friction), or the scene itself without one."""
    record = match_record(scene)
    if record is None:
        return scene
    keys = {"grains.restitution": record["restitution"], "grains.friction": record["friction"],
            "grains.beta0": record["beta0"], "edmd.match": "none"}
    if scene.edmd.contacts == "frictional" and scene.edmd.static_friction is None:
        # the lasting contacts keep LIGGGHTS' coefficient, not the fitted one
        keys["edmd.static_friction"] = scene.grains.friction
    return scene.replace(**keys)
