"""The default comparison scene and the per-model materials, built from code (needs bpy).

Scene (scene units: 1 unit = ``MM_PER_UNIT`` mm): a subdivided Suzanne as a head-like form, a thin
ear-like slab lit from behind by a rim light so transmission shows, a large key area light, a bright world as the
fill, a flat swatch, and a close-up camera on the ear's rim. Each model gets the same scene; only the skin material
(or, for the reference, the skin objects) change.
"""

from __future__ import annotations

import math

import numpy as np

from .cycles_harness import new_material

#: The head is 2 units ≈ 200 mm across.
MM_PER_UNIT = 100.0
SKIN_OBJECTS = ("Head", "Ear", "Swatch")
#: The fill: a uniform world (linear RGB), and the key light's size (units).
WORLD_RGB, KEY_SIZE, RIM_SIZE = (0.09, 0.09, 0.1), 4.0, 3.0
#: Width (mm) the close-up camera sees.
CLOSEUP_MM = 25.0
#: Volume (and total) bounce limit of the path-traced reference (Blender's maximum).
VOLUME_BOUNCES = 1024
#: Gap between the epidermis shell's inner face and the dermis below, as a fraction of the epidermis thickness
#: (index-matched, so light only flies across it), kept well above single-precision ray offsets.
INTERFACE_GAP = 0.02


def _bpy():
    import bpy

    return bpy


def build_scene(resolution=(320, 200), samples=32, seed=0):
    """Reset and build the default scene; returns the scene."""
    bpy = _bpy()
    from .cycles_harness import reset_scene, uniform_world

    sc = reset_scene(samples, seed)  # empty file, Cycles CPU, fixed seed, no denoise/adaptive
    cy = sc.cycles
    cy.max_bounces = 16
    cy.volume_bounces = 0
    cy.transparent_max_bounces = 16
    cy.sample_clamp_indirect = 0.0
    cy.pixel_filter_type = "BLACKMAN_HARRIS"
    sc.render.resolution_x, sc.render.resolution_y = resolution
    sc.render.resolution_percentage = 100
    sc.render.film_transparent = True
    sc.unit_settings.scale_length = MM_PER_UNIT / 1000.0
    sc.view_settings.view_transform = "AgX"
    sc.world = uniform_world("ambient", WORLD_RGB)
    # head: Suzanne + subdivision
    mesh = bpy.data.meshes.new("HeadMesh")
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_monkey(bm)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    head = bpy.data.objects.new("Head", mesh)
    head.location = (-0.55, 0.0, 0.0)
    head.rotation_euler = (math.radians(90), 0, math.radians(-20))
    mod = head.modifiers.new("Subsurf", "SUBSURF")
    mod.levels = mod.render_levels = 2
    sc.collection.objects.link(head)
    # ear-like slab: thin rounded disk, 4 mm thick, standing up, lit from behind
    ear_mesh = bpy.data.meshes.new("EarMesh")
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, segments=64, radius1=0.45, radius2=0.45, depth=0.04)
    bm.to_mesh(ear_mesh)
    bm.free()
    ear = bpy.data.objects.new("Ear", ear_mesh)
    ear.location = (0.85, 0.2, 0.15)
    ear.rotation_euler = (math.radians(90), 0, math.radians(10))
    ear.scale = (0.75, 1.0, 1.0)
    sc.collection.objects.link(ear)
    # flat-lit swatch
    sw_mesh = bpy.data.meshes.new("SwatchMesh")
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    for v in bm.verts:
        v.co.x *= 0.5
        v.co.z *= 0.5
        v.co.y = v.co.y * 0.3
    bm.to_mesh(sw_mesh)
    bm.free()
    sw = bpy.data.objects.new("Swatch", sw_mesh)
    sw.location = (0.85, 0.6, -0.75)
    sc.collection.objects.link(sw)
    # camera
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 50
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (0.1, -6.2, 0.1)
    cam.rotation_euler = (math.radians(90), 0, 0)
    sc.collection.objects.link(cam)
    sc.camera = cam
    # the close-up: 25 mm of the ear's rim, backlit, where a mean free path spans pixels (orthographic, front view)
    close = bpy.data.cameras.new("Closeup")
    close.type, close.ortho_scale = "ORTHO", CLOSEUP_MM / MM_PER_UNIT
    close_obj = bpy.data.objects.new("Closeup", close)
    close_obj.location = (1.12, -3.0, 0.12)
    close_obj.rotation_euler = (math.radians(90), 0, 0)
    sc.collection.objects.link(close_obj)
    # lights: a large key (front-left), a rim behind the ear and a bright world as the fill. The reference's
    # dielectric surface blocks next-event estimation from inside the skin, so its walks must find the lights by
    # chance: large lights and a bright world are what they find (issue #14).
    def area(name, loc, rot, power, size):
        data = bpy.data.lights.new(name, "AREA")
        data.energy = power
        data.size = size
        obj = bpy.data.objects.new(name, data)
        obj.location = loc
        obj.rotation_euler = tuple(math.radians(a) for a in rot)
        sc.collection.objects.link(obj)
        return obj

    area("Key", (-3.0, -3.5, 2.5), (55, 0, -40), 700.0, KEY_SIZE)
    area("Rim", (1.0, 2.2, 0.2), (-90, 0, 0), 300.0, RIM_SIZE)
    return sc


def terminator_view(terminator: np.ndarray, width_mm: float, zoom: float = 16.0):
    """Where the terminator band lies in the main camera's frame: (shift_x, shift_y, width_mm) for a camera at the
    main camera's place with ``zoom`` × its focal length, centred on the band's pixel centroid; None if no band."""
    if not terminator.any():
        return None
    h, w = terminator.shape
    rows, cols = np.nonzero(terminator)
    u, v = (cols.mean() + 0.5) / w - 0.5, 0.5 - (rows.mean() + 0.5) / h
    return float(u * zoom), float(v * zoom * h / w), float(width_mm), zoom


def add_zoom_camera(sc, name: str, shift_x: float, shift_y: float, width_mm: float, zoom: float):
    """A camera at the scene camera's place and orientation with ``zoom`` × its lens, shifted onto a point of its
    frame (shifts in units of the frame width, as Blender's), its own resolution set by the caller."""
    bpy = _bpy()
    main = sc.camera
    data = main.data.copy()
    data.name = name
    data.lens = main.data.lens * zoom
    data.shift_x, data.shift_y = shift_x, shift_y
    data.sensor_fit = "HORIZONTAL"
    cam = bpy.data.objects.new(name, data)
    cam.location, cam.rotation_euler = main.location.copy(), main.rotation_euler.copy()  # matrix_world is not
    # evaluated yet in a scene built from code
    sc.collection.objects.link(cam)
    return cam


def region_masks(resolution, seed: int = 0) -> dict:
    """Pixel masks (H, W) of the default scene's regions: ``head``, ``ear``, ``swatch`` (an object-colour render),
    and on the head, ``lit`` (key-light shading above half its 99th percentile) and ``terminator`` (3–30 %): the
    band where the shadow side begins, where subsurface light shows most. Renders two cheap frames."""
    bpy = _bpy()
    import os
    import tempfile

    from .cycles_harness import empty_material, uniform_world
    from .image_io import read_image

    def frame(sc, name):
        path = os.path.join(tempfile.mkdtemp(prefix="mls_mask_"), name + ".exr")
        sc.render.filepath = path
        sc.render.image_settings.file_format = "OPEN_EXR"
        sc.render.image_settings.color_depth = "32"
        bpy.ops.render.render(write_still=True)
        return read_image(path)

    sc = build_scene(resolution, 4, seed)
    sc.cycles.pixel_filter_type = "BOX"
    sc.world = uniform_world("black", (0.0, 0.0, 0.0))
    for name, rgb in zip(SKIN_OBJECTS, ((1, 0, 0), (0, 1, 0), (0, 0, 1))):
        mat, out = empty_material("id " + name)
        em = mat.node_tree.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*rgb, 1.0)
        mat.node_tree.links.new(em.outputs[0], out.inputs["Surface"])
        assign(mat, [bpy.data.objects[name]])
    ids = frame(sc, "ids")[..., :3]
    white = new_material("white")
    white.node_tree.nodes.get("Principled BSDF").inputs["Specular IOR Level"].default_value = 0.0
    assign(white)
    bpy.data.objects["Rim"].hide_render = True
    sc.cycles.samples = 16
    shade = frame(sc, "key")[..., :3].mean(axis=2)
    head, ear, swatch = (ids[..., c] > 0.9 for c in range(3))
    p99 = float(np.percentile(shade[head], 99)) if head.any() else 1.0
    return {"head": head, "ear": ear, "swatch": swatch, "lit": head & (shade > 0.5 * p99),
            "terminator": head & (shade > 0.03 * p99) & (shade < 0.3 * p99)}


def skin_objects():
    bpy = _bpy()
    return [bpy.data.objects[n] for n in SKIN_OBJECTS]


def without_specular(material) -> None:
    """Switch off the dielectric specular layer of every Principled BSDF in the material (and its groups)."""
    trees = [material.node_tree]
    trees += [n.node_tree for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeGroup" and n.node_tree]
    for tree in trees:
        for node in tree.nodes:
            if node.bl_idname == "ShaderNodeBsdfPrincipled":
                for sock in node.inputs:
                    if sock.name == "Specular IOR Level":
                        sock.default_value = 0.0


def assign(material, objects=None) -> None:
    for obj in objects or skin_objects():
        obj.data.materials.clear()
        obj.data.materials.append(material)


def diffuse_material(name: str, rgb, roughness: float, ior: float = 1.4):
    """(1) BRDF only: a Principled surface with no subsurface and the same total diffuse reflectance."""
    mat = new_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (*[float(x) for x in rgb], 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["IOR"].default_value = ior
    return mat


def default_skin_material(name: str, rgb, roughness: float, ior: float = 1.4, unit_factor: float = 1.0):
    """(5) What a user gets by hand: Random Walk (Skin) with Blender's default radius and scale (the skin's IOR, so
    its specular layer is every model's). ``unit_factor``: scene units of the comparison scene per unit of this one
    (the same default material, at the comparison scene's size)."""
    mat = new_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.subsurface_method = "RANDOM_WALK_SKIN"
    bsdf.inputs["IOR"].default_value = ior
    bsdf.inputs["Subsurface Scale"].default_value *= unit_factor
    bsdf.inputs["Base Color"].default_value = (*[float(x) for x in rgb], 1.0)
    bsdf.inputs["Subsurface Weight"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = roughness
    return mat


def baked_material(name: str, bake_json: dict, roughness: float, mm_per_unit: float | None = None):
    """(2)/(3) a baked Multilayer Skin group (its own group per model, so both stay in the file)."""
    bpy = _bpy()
    from ...nodes.skin_group import apply_to_material, find_group

    mat = new_material(name)
    apply_to_material(mat, bake_json, None, roughness, mm_per_unit or MM_PER_UNIT)
    find_group(mat).name = f"Multilayer Skin ({name})"
    return mat


def principled_volume_inputs(sigma_a, sigma_s) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
    """(Density, Color, Absorption Color) of a Principled Volume with RGB coefficients σa, σs (any one unit).

    Cycles (``svm_node_principled_volume``) scatters Color × Density and absorbs
    max(1 − Color, 0) · max(1 − √(Absorption Color), 0) × Density; with Density the largest σt every channel's
    Color = σs / Density and √(Absorption Color) = 1 − σa / (Density − σs) lie in [0, 1].
    """
    sa, ss = np.asarray(sigma_a, float), np.asarray(sigma_s, float)
    density = float((sa + ss).max())
    if density <= 0:
        return 0.0, (1.0, 1.0, 1.0), (1.0, 1.0, 1.0)
    color = ss / density
    rest = density - ss  # what Color leaves to absorb, ≥ σa
    root = np.where(rest > 0, 1.0 - sa / np.where(rest > 0, rest, 1.0), 1.0)
    return density, tuple(float(x) for x in color), tuple(float(x) for x in np.clip(root, 0.0, 1.0) ** 2)


def _volume_material(name: str, sigma_a_mm, sigma_s_mm, g: float, mm_per_unit: float | None = None):
    """Homogeneous volume with RGB coefficients (1/mm → 1/unit) behind a transparent (index-matched) surface.

    One Principled Volume, not Volume Absorption + Volume Scatter: Cycles reserves 32 closures for every volume
    closure node when it sizes a shader (``ShaderGraph::get_num_closures``), so two of them and the surface made
    65 > 64 and the warning "Maximum number of closures exceeded" (a static count, clamped to 64 — no closure was
    ever dropped, since a volume point holds two — but a warning that hid any real one).
    """
    from .cycles_harness import empty_material

    mat, out = empty_material(name)
    nt = mat.node_tree
    scale = mm_per_unit or MM_PER_UNIT
    density, color, absorption = principled_volume_inputs(np.asarray(sigma_a_mm, float) * scale,
                                                          np.asarray(sigma_s_mm, float) * scale)
    vol = nt.nodes.new("ShaderNodeVolumePrincipled")
    vol.inputs["Density"].default_value = density
    vol.inputs["Color"].default_value = (*color, 1.0)
    vol.inputs["Absorption Color"].default_value = (*absorption, 1.0)
    vol.inputs["Anisotropy"].default_value = g
    nt.links.new(vol.outputs[0], out.inputs["Volume"])
    surf = nt.nodes.new("ShaderNodeBsdfTransparent")
    nt.links.new(surf.outputs[0], out.inputs["Surface"])
    return mat


def layered_reference(epi: dict, derm: dict, thickness_mm: float, g: float, objects=None,
                      mm_per_unit: float | None = None, eta: float | None = None, roughness: float = 0.4) -> None:
    """(4) Ground truth: each skin object becomes an epidermis shell of the preset's thickness over a dermis
    volume (separate objects, transparent faces, one shader each), path traced in Cycles (:data:`VOLUME_BOUNCES`
    bounces) with anisotropy ``g``.

    ``eta`` a number: the object itself becomes the skin's dielectric surface just above the layers (Glass BSDF of
    index ``eta`` and ``roughness``, no volume): Fresnel in and out, total internal reflection, and the specular
    reflection of the other models; the profile physics and the Monte Carlo model the same rough face
    (``Stack.roughness``; flat slabs against both: README, ``scripts/surface_roughness_check.py``). The boundary blocks
    next-event estimation from inside, so only large lights and a bright world reach the walk
    (:func:`build_scene`). ``eta`` None: index-matched (the object is hidden). Measured on flat slabs against the
    project's Monte Carlo (tests/test_render.py).

    ``epi``/``derm``: {"sigma_a": rgb, "sigma_s": rgb} in 1/mm (per band).
    """
    bpy = _bpy()
    cy = bpy.context.scene.cycles
    # Cycles caps *all* bounces at max_bounces: the walk in a high-albedo dermis needs hundreds of events.
    cy.max_bounces = cy.volume_bounces = VOLUME_BOUNCES
    cy.transmission_bounces = cy.glossy_bounces = VOLUME_BOUNCES
    # every crossing of the index-matched interface is a transparent bounce, and a walk near it crosses it often
    cy.transparent_max_bounces = VOLUME_BOUNCES
    scale = mm_per_unit or MM_PER_UNIT
    d_units = thickness_mm / scale
    gap = INTERFACE_GAP * d_units
    epi_mat = _volume_material("Reference epidermis", epi["sigma_a"], epi["sigma_s"], g, scale)
    derm_mat = _volume_material("Reference dermis", derm["sigma_a"], derm["sigma_s"], g, scale)
    boundary = None if eta is None else _glass_material("Reference surface", eta, roughness)
    for obj in list(objects or skin_objects()):
        # the layers are separate objects, each with one shader: a shell whose faces carry two shaders (glass outside,
        # transparent inside) broke Cycles' volume stack (a flat slab rendered 7–11 % dark)
        epidermis = _inset_copy(obj, gap if boundary is not None else 0.0, " epidermis")
        epidermis.data.materials.append(epi_mat)
        shell = epidermis.modifiers.new("EpidermisShell", "SOLIDIFY")
        shell.thickness = d_units - (gap if boundary is not None else 0.0)
        shell.offset = -1.0
        shell.use_even_offset = True
        shell.use_quality_normals = True
        dermis = _inset_copy(obj, d_units + gap, " dermis")
        dermis.data.materials.append(derm_mat)
        obj.data.materials.clear()
        if boundary is not None:  # the skin's surface itself: a dielectric over the layers (no volume of its own)
            obj.data.materials.append(boundary)
        else:
            obj.hide_render = True


def _inset_copy(obj, depth: float, suffix: str):
    """A linked-into-the-scene copy of ``obj`` moved ``depth`` (units) inward along its vertex normals, no materials."""
    bpy = _bpy()
    inner = obj.copy()
    inner.data = obj.data.copy()
    inner.name = obj.name + suffix
    inner.data.materials.clear()
    if depth > 0:
        disp = inner.modifiers.new("Inset", "DISPLACE")
        disp.direction = "NORMAL"
        disp.mid_level = 0.0
        disp.strength = -depth  # after the object's own modifiers (subdivision): along the smooth normals
    bpy.context.scene.collection.objects.link(inner)
    return inner


def _glass_material(name: str, eta: float, roughness: float):
    """A rough dielectric boundary (Glass BSDF) without a volume: rough both ways in and out."""
    from .cycles_harness import empty_material

    mat, out = empty_material(name)
    glass = mat.node_tree.nodes.new("ShaderNodeBsdfGlass")
    glass.inputs["IOR"].default_value = float(eta)
    glass.inputs["Roughness"].default_value = float(roughness)
    mat.node_tree.links.new(glass.outputs[0], out.inputs["Surface"])
    return mat
