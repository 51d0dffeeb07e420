"""The "Multilayer Skin" shader node group, built from code and updated in place (needs bpy).

Inside the group: one Principled BSDF per lobe (subsurface only: Subsurface Weight 1, the lobe's Base Color
and Radius in scene units, Subsurface Scale 1, IOR and Subsurface IOR from the bake, the skin's specular on
top), mixed by Mix Shader nodes with the lobe weights. Base Color and Radius are multiplied by ratio curves of
the Melanin Map and Hemoglobin Map inputs (RGB Curves, piecewise linear, baked from the physics by
:mod:`addon.bake.lookup`). Radii are divided by the "mm per Unit" input, so a model at any scale renders right.

Re-baking rebuilds only the nodes inside the group (tagged ``mls_generated``) and keeps the group datablock,
its interface and every link the user made to the group node: no ``.001`` duplicates.
"""

from __future__ import annotations

import numpy as np

GROUP_NAME = "Multilayer Skin"
TAG = "mls_generated"
INPUTS = (
    # name, socket type, default, min, max, description
    ("Melanin Map", "NodeSocketFloat", 0.5, 0.0, 1.0, "Non-Color 0–1: 0.5 = the preset's melanin, 0 = ¼×, 1 = 4× (×2 per 0.25)"),
    ("Hemoglobin Map", "NodeSocketFloat", 0.5, 0.0, 1.0, "Non-Color 0–1: 0.5 = the preset's hemoglobin, 0 = ¼×, 1 = 4× (×2 per 0.25)"),
    ("Roughness", "NodeSocketFloat", 0.4, 0.0, 1.0, "specular roughness of the skin surface"),
    ("mm per Unit", "NodeSocketFloat", 1000.0, 1e-6, 1e9, "millimetres per scene unit (1000 for metres)"),
    ("Normal", "NodeSocketVector", None, None, None, "shading normal"),
)
FACTOR_INPUTS = ("Melanin Map", "Hemoglobin Map", "Roughness")


def _bpy():
    import bpy

    return bpy


def ensure_interface(ng, eevee: bool = False) -> None:
    """Create missing interface sockets (never removes or renames the user's links); ``eevee``: also the "EEVEE"
    shader output."""
    have = {(item.name, item.in_out) for item in ng.interface.items_tree if item.item_type == "SOCKET"}
    for name, stype, default, lo, hi, desc in INPUTS:
        if (name, "INPUT") not in have:
            s = ng.interface.new_socket(name=name, in_out="INPUT", socket_type=stype, description=desc)
            if default is not None:
                s.default_value, s.min_value, s.max_value = default, lo, hi
            if name == "Normal":
                s.hide_value = True
    for item in ng.interface.items_tree:  # 0–1 inputs are Factor sliders (also on groups made before)
        if item.item_type == "SOCKET" and item.in_out == "INPUT" and item.name in FACTOR_INPUTS:
            try:
                item.subtype = "FACTOR"
            except (AttributeError, TypeError):  # a Blender whose interface sockets have no subtype
                pass
    if ("Shader", "OUTPUT") not in have:
        ng.interface.new_socket(name="Shader", in_out="OUTPUT", socket_type="NodeSocketShader",
                                description="Cycles (and every engine without its own Material Output)")
    if eevee and ("EEVEE", "OUTPUT") not in have:
        ng.interface.new_socket(name="EEVEE", in_out="OUTPUT", socket_type="NodeSocketShader",
                                description="EEVEE's lobe, fitted to EEVEE's measured screen-space blur")


def group_name(material) -> str:
    """Each material owns its group, named after it: baking one material never rewrites another's skin."""
    return f"{GROUP_NAME} ({material.name})"


def other_users(ng, material) -> list[str]:
    """Names of the other materials whose node trees use the group ``ng``."""
    return [m.name for m in _bpy().data.materials if m != material and m.node_tree is not None
            and any(n.bl_idname == "ShaderNodeGroup" and n.node_tree == ng for n in m.node_tree.nodes)]


def find_group(material):
    """The node group this material's group node uses, if it was made by us."""
    if material is None or material.node_tree is None:
        return None
    for node in material.node_tree.nodes:
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None and node.node_tree.get(TAG):
            return node.node_tree
    return None


def _input(node, name):
    for sock in node.inputs:
        if sock.name == name:
            return sock
    raise KeyError(name)


def _curve_node(nodes, x: np.ndarray, y: np.ndarray, label: str, loc):
    """RGB Curves with one piecewise-linear curve per channel (y may exceed 1: clipping off)."""
    node = nodes.new("ShaderNodeRGBCurve")
    node.label = label
    node.location = loc
    node[TAG] = True
    cm = node.mapping
    cm.use_clip = False
    for c in range(3):
        curve = cm.curves[c]
        while len(curve.points) > 2:
            curve.points.remove(curve.points[-1])
        curve.points[0].location = (float(x[0]), float(y[0, c]))
        curve.points[1].location = (float(x[-1]), float(y[-1, c]))
        for xi, yi in zip(x[1:-1], y[1:-1, c]):
            curve.points.new(float(xi), float(yi))
        for p in curve.points:
            p.handle_type = "VECTOR"
    cm.update()
    return node


def _lobe(nodes, links, gin, lobe: dict, j: int, method: str | None, lookups: dict | None, label: str):
    """One Principled BSDF lobe (index ``j`` into the lookups' lobe axis) with its colour, radius and map curves;
    returns the BSDF node. ``method`` None: leave the subsurface method at its default (EEVEE ignores it)."""
    y0 = -j * 700
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    bsdf[TAG] = True
    bsdf.location = (300, y0)
    bsdf.label = label
    if method:
        bsdf.subsurface_method = method
    _input(bsdf, "Subsurface Weight").default_value = 1.0
    _input(bsdf, "Subsurface Scale").default_value = 1.0
    _input(bsdf, "IOR").default_value = lobe["ior"]
    _input(bsdf, "Subsurface IOR").default_value = lobe["ior"]
    _input(bsdf, "Subsurface Anisotropy").default_value = lobe["anisotropy"]
    links.new(gin.outputs["Roughness"], _input(bsdf, "Roughness"))
    links.new(gin.outputs["Normal"], _input(bsdf, "Normal"))
    color = nodes.new("ShaderNodeRGB")
    color[TAG] = True
    color.location = (-700, y0)
    color.outputs[0].default_value = (*lobe["base_color"], 1.0)
    radius = nodes.new("ShaderNodeCombineXYZ")
    radius[TAG] = True
    radius.location = (-700, y0 - 200)
    for k, axis in enumerate("XYZ"):
        radius.inputs[axis].default_value = lobe["radius_mm"][k]
    col_out, rad_out = color.outputs[0], radius.outputs[0]
    for i, (key, lk) in enumerate(sorted((lookups or {}).items())):
        map_in = gin.outputs["Melanin Map" if key == "melanin" else "Hemoglobin Map"]
        x = np.asarray(lk["x"])
        for kind, src in (("color", col_out), ("radius", rad_out)):
            ratios = np.asarray(lk[f"{kind}_ratio"])[:, j, :]
            curve = _curve_node(nodes, x, ratios, f"{key} → {kind} (lobe {j + 1})",
                                (-450 + 150 * i, y0 - (0 if kind == "color" else 250)))
            comb = nodes.new("ShaderNodeCombineColor")
            comb[TAG] = True
            comb.location = (curve.location[0] - 150, curve.location[1])
            for ch in ("Red", "Green", "Blue"):
                links.new(map_in, comb.inputs[ch])
            links.new(comb.outputs[0], curve.inputs["Color"])
            mul = nodes.new("ShaderNodeVectorMath")
            mul[TAG] = True
            mul.operation = "MULTIPLY"
            mul.location = (curve.location[0] + 100, curve.location[1] - 80)
            links.new(src, mul.inputs[0])
            links.new(curve.outputs[0], mul.inputs[1])
            if kind == "color":
                col_out = mul.outputs[0]
            else:
                rad_out = mul.outputs[0]
    to_units = nodes.new("ShaderNodeVectorMath")
    to_units[TAG] = True
    to_units.operation = "DIVIDE"
    to_units.location = (100, y0 - 250)
    links.new(rad_out, to_units.inputs[0])
    links.new(gin.outputs["mm per Unit"], to_units.inputs[1])
    links.new(col_out, _input(bsdf, "Base Color"))
    links.new(to_units.outputs[0], _input(bsdf, "Subsurface Radius"))
    return bsdf


def build_group(bake: dict, lookups: dict | None = None, roughness: float = 0.4, ng=None):
    """Create (or rebuild in place) the group for ``bake`` (the JSON of :class:`addon.bake.BakeResult`).

    The "Shader" output mixes the Cycles lobes; a bake with an ``eevee`` part also feeds the "EEVEE" output from
    its own lobe (lobe index len(lobes) in the lookups). A bake for EEVEE alone feeds both outputs from that lobe.
    """
    bpy = _bpy()
    if ng is None:
        ng = bpy.data.node_groups.new(GROUP_NAME, "ShaderNodeTree")
    ng[TAG] = True
    ensure_interface(ng, eevee="eevee" in bake)
    nodes, links = ng.nodes, ng.links
    for node in [n for n in nodes if n.get(TAG)]:
        nodes.remove(node)
    gin = nodes.new("NodeGroupInput")
    gout = nodes.new("NodeGroupOutput")
    for n in (gin, gout):
        n[TAG] = True
    gin.location, gout.location = (-1200, 0), (900, 0)
    method = bake.get("method")
    shaders = []
    for j, lobe in enumerate(bake["lobes"]):
        bsdf = _lobe(nodes, links, gin, lobe, j, method, lookups, f"lobe {j + 1} (weight {lobe['weight']:.3f})")
        shaders.append((lobe["weight"], bsdf.outputs[0]))
    eevee_out = None
    if "eevee" in bake:
        n = len(bake["lobes"])
        eevee_out = _lobe(nodes, links, gin, bake["eevee"]["lobes"][0], n, None, lookups, "EEVEE lobe").outputs[0]
        links.new(eevee_out, gout.inputs["EEVEE"])
    if shaders:
        acc_w, acc = shaders[0]
        for j, (w, out) in enumerate(shaders[1:], start=1):
            mix = nodes.new("ShaderNodeMixShader")
            mix[TAG] = True
            mix.location = (600, -j * 300)
            mix.inputs["Fac"].default_value = w / (acc_w + w)
            links.new(acc, mix.inputs[1])
            links.new(out, mix.inputs[2])
            acc, acc_w = mix.outputs[0], acc_w + w
    else:
        acc = eevee_out
    links.new(acc, gout.inputs["Shader"])
    if eevee_out is None and "EEVEE" in gout.inputs:  # a Cycles-only re-bake of a group made for both: EEVEE gets
        links.new(acc, gout.inputs["EEVEE"])  # the Cycles lobes rather than nothing (black)
    for item in ng.interface.items_tree:
        if item.item_type == "SOCKET" and item.name == "Roughness":
            item.default_value = roughness
    ng["mls_bake"] = str(bake.get("method", "") or bake.get("engine", ""))
    return ng


def ensure_node_tree(material) -> None:
    """Give ``material`` its shader nodes: Blender 4.x materials can be node-less (a new one until ``use_nodes`` is
    set, or one a user switched off); 5.x always has nodes and deprecates the property."""
    import bpy

    if material.node_tree is None or (bpy.app.version < (5, 0, 0) and not material.use_nodes):
        material.use_nodes = True  # (read only before 5.0, where the property is not deprecated)


def apply_to_material(material, bake: dict, lookups: dict | None = None, roughness: float = 0.4,
                      mm_per_unit: float | None = None, notes: list[str] | None = None):
    """Create or update the group and its node in ``material``; returns the group node.

    The first bake links the group to the Material Output's Surface; a shader that was linked there stays in
    the tree, unlinked, and ``notes`` says so. A re-bake leaves the wiring as the user has it (it only updates
    the group's values). A new group is named after the material (:func:`group_name`).
    """
    ensure_node_tree(material)
    existing = find_group(material)
    ng = build_group(bake, lookups, roughness, existing)
    if existing is None:
        ng.name = group_name(material)
    nt = material.node_tree
    node = next((n for n in nt.nodes if n.bl_idname == "ShaderNodeGroup" and n.node_tree == ng), None)
    created = node is None
    if created:
        node = nt.nodes.new("ShaderNodeGroup")
        node.node_tree = ng
        node.name = node.label = GROUP_NAME
        node.location = (-300, 300)
    if mm_per_unit is not None:
        node.inputs["mm per Unit"].default_value = mm_per_unit
    node.inputs["Roughness"].default_value = roughness
    out = next((n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output
                and n.target != "EEVEE"), None)  # (each target has its own active output)
    if out is None:
        out = nt.nodes.new("ShaderNodeOutputMaterial")
    if created or not out.inputs["Surface"].is_linked:
        if out.inputs["Surface"].is_linked and notes is not None:
            prev = out.inputs["Surface"].links[0].from_node
            if prev != node:
                notes.append(f"Material Output ▸ Surface was '{prev.name}'; it is now the Multilayer Skin group "
                             f"('{prev.name}' is kept in the material, unlinked)")
        nt.links.new(node.outputs["Shader"], out.inputs["Surface"])
    if "eevee" in bake:
        eevee_output(nt, node)
    return node


EEVEE_OUTPUT = "Material Output (EEVEE)"


def eevee_output(nt, node):
    """The material's EEVEE-only Material Output (made once, target EEVEE) fed by the group's "EEVEE" output: EEVEE
    renders it and every other engine keeps the output it had (Blender prefers an output whose target matches)."""
    out = next((n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.target == "EEVEE"), None)
    if out is None:
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        out.name = out.label = EEVEE_OUTPUT
        out.target = "EEVEE"
        out.location = (node.location[0] + 300, node.location[1] - 250)
    if not out.inputs["Surface"].is_linked or out.inputs["Surface"].links[0].from_node == node:
        nt.links.new(node.outputs["EEVEE"], out.inputs["Surface"])
    return out


def scene_mm_per_unit(scene) -> float:
    """Millimetres per Blender unit from the scene's unit scale (1 unit = scale_length metres)."""
    return 1000.0 * float(scene.unit_settings.scale_length)
