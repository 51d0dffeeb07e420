"""Flat-slab albedo of the comparison's reference and product bake against the view angle and the surface roughness.

    ./run.sh out && .venv/bin/python scripts/surface_roughness_check.py out/metrics.json [--angles 0,30,50,70]
        [--samples 256] [--roughness 0.4,0] [--monte-carlo N]

A flat slab of the render's skin (its reference bands and its product bake, from the job's metrics.json) under a
uniform white world, seen by an orthographic camera at each view angle: by reciprocity the pixel is the
directional albedo (specular layer included). ``--grazing`` lights it from a band of sky 70–84° from the normal
instead (a terminator's light). Prints one line per model and angle: the product bake at the job's roughness and
the reference with its Glass boundary at each roughness; ``--monte-carlo N`` adds the project's Monte Carlo of the
same slab under each face (white world only), an independent check of the reference (README, "The skin's rough
surface, and where the product still departs from the reference").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("metrics")
    ap.add_argument("--angles", default="0,30,50,70")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--roughness", default=None, help="reference glass roughness values (default: the job's, and 0)")
    ap.add_argument("--monte-carlo", type=int, default=0, metavar="N",
                    help="also the project's Monte Carlo of the same slab (N photons per band) at each angle and "
                         "roughness: E(θ) + (1 − E(θ)) R(θ), the directional albedo the white world's pixel is")
    ap.add_argument("--grazing", action="store_true",
                    help="light only from a band of sky 70–84° from the normal on one side (where a terminator is "
                         "lit), instead of the whole white world")
    args = ap.parse_args()
    from multilayer_skin.addon.blender import cycles_harness as H
    from multilayer_skin.addon.blender import render_scene as S
    from multilayer_skin.addon.skin.presets import load_library

    m = json.loads(Path(args.metrics).read_text())
    skin = load_library("/nonexistent").get(m["preset"]).skin
    g, bands, rough = m["reference_anisotropy"], m["bands"], float(m["roughness"])

    def medium(d):
        return {"sigma_a": d["sigma_a"], "sigma_s": (np.array(d["sigma_s_reduced"]) / (1 - g)).tolist()}

    def grazing_band(world) -> None:
        """The world's Background strength × 1 for directions 70–84° from +z with x > 0, else 0."""
        nodes, links = world.node_tree.nodes, world.node_tree.links
        bg = next(n for n in nodes if n.type == "BACKGROUND")
        coord, xyz = nodes.new("ShaderNodeTexCoord"), nodes.new("ShaderNodeSeparateXYZ")
        links.new(coord.outputs["Generated"], xyz.inputs[0])
        tests = []
        for axis, op, value in (("Z", "GREATER_THAN", np.cos(np.radians(84))), ("Z", "LESS_THAN", np.cos(np.radians(70))),
                                ("X", "GREATER_THAN", 0.0)):
            node = nodes.new("ShaderNodeMath")
            node.operation = op
            links.new(xyz.outputs[axis], node.inputs[0])
            node.inputs[1].default_value = float(value)
            tests.append(node)
        both = nodes.new("ShaderNodeMath")
        both.operation = "MULTIPLY"
        links.new(tests[0].outputs[0], both.inputs[0])
        links.new(tests[1].outputs[0], both.inputs[1])
        band = nodes.new("ShaderNodeMath")
        band.operation = "MULTIPLY"
        links.new(both.outputs[0], band.inputs[0])
        links.new(tests[2].outputs[0], band.inputs[1])
        links.new(band.outputs[0], bg.inputs["Strength"])

    def albedo(build, theta: float) -> np.ndarray:
        sc, slab = H.white_world_slab(args.samples)
        if args.grazing:
            grazing_band(sc.world)
        build(slab)
        H.albedo_camera(sc, slab, theta)
        return H.mean_over_seeds(sc)

    angles = [float(a) for a in args.angles.split(",")]
    roughs = [float(r) for r in args.roughness.split(",")] if args.roughness else [rough, 0.0]
    for theta in angles:
        def product(slab):
            S.assign(S.baked_material("product", m["bakes"]["multipole"], rough, 1.0), [slab])
        print(f"product bake   roughness {rough:g}  {theta:4.0f}°  {np.round(albedo(product, theta), 4)}", flush=True)
        for r in roughs:
            def rough_glass(slab, r=r):
                S.layered_reference(medium(bands["epidermis"]), medium(bands["dermis"]), skin.epidermis_mm, g, [slab],
                                    1.0, eta=skin.eta, roughness=r)
            print(f"reference      glass roughness {r:g}  {theta:4.0f}°  {np.round(albedo(rough_glass, theta), 4)}",
                  flush=True)
            if args.monte_carlo and not args.grazing:
                mc = monte_carlo_albedo(medium(bands["epidermis"]), medium(bands["dermis"]), skin, g, r, theta,
                                        args.monte_carlo)
                print(f"Monte Carlo    face roughness {r:g}   {theta:4.0f}°  {np.round(mc, 4)}", flush=True)
    return 0


def monte_carlo_albedo(epi: dict, derm: dict, skin, g: float, roughness: float, theta: float,
                       photons: int) -> np.ndarray:
    """Directional albedo of the reference's slab (media ``epi`` and ``derm`` as the reference gets them: σa, σs
    per band; air above a face of GGX ``roughness``) at ``theta`` degrees from the project's Monte Carlo: what the
    surface reflects, E(θ), plus what enters and comes back out, (1 − E(θ)) R(θ) — by reciprocity the pixel of a
    uniform white world seen at θ."""
    from multilayer_skin.addon.physics.layers import Layer, Stack
    from multilayer_skin.addon.physics.montecarlo import simulate_stack

    def layer(m, thickness):
        return Layer.create(m["sigma_a"], sigma_s=m["sigma_s"], g=[g] * 3, thickness_mm=thickness, eta=skin.eta)

    stack = Stack((layer(epi, skin.epidermis_mm), layer(derm, float("inf"))), 1.0, skin.eta, channels=("R", "G", "B"),
                  roughness=roughness)
    ref = simulate_stack(stack, photons, [1.0], seed=5, incidence_deg=theta)
    return ref.R_specular + (1.0 - ref.R_specular) * ref.R_total


if __name__ == "__main__":
    raise SystemExit(main())
