"""The default comparison scene and the per-model materials, built from code (needs bpy).

Scene (scene units: 1 unit = ``MM_PER_UNIT`` mm): a subdivided Suzanne as a head-like form, a thin
ear-like slab lit from behind by a rim light so transmission shows, a key area light, and a flat swatch.
Each model gets the same scene; only the skin material (or, for the reference, the skin objects) change.
"""

from __future__ import annotations

import math

import numpy as np

from .cycles_harness import new_material

#: The head is 2 units ≈ 200 mm across.
MM_PER_UNIT = 100.0
SKIN_OBJECTS = ("Head", "Ear", "Swatch")
#: Volume (and total) bounce limit of the path-traced reference.
VOLUME_BOUNCES = 512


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
    sc.world = uniform_world("ambient", (0.02, 0.02, 0.025))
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
    # lights: key (front-left area), rim behind the ear, fill
    def area(name, loc, rot, power, size):
        data = bpy.data.lights.new(name, "AREA")
        data.energy = power
        data.size = size
        obj = bpy.data.objects.new(name, data)
        obj.location = loc
        obj.rotation_euler = tuple(math.radians(a) for a in rot)
        sc.collection.objects.link(obj)
        return obj

    area("Key", (-3.0, -3.5, 2.5), (55, 0, -40), 600.0, 2.0)
    area("Rim", (1.0, 2.2, 0.2), (-90, 0, 0), 250.0, 0.5)
    area("Fill", (3.0, -3.0, 0.5), (80, 0, 45), 60.0, 3.0)
    return sc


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


def diffuse_material(name: str, rgb, roughness: float):
    """(1) BRDF only: a Principled surface with no subsurface and the same total diffuse reflectance."""
    mat = new_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (*[float(x) for x in rgb], 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["IOR"].default_value = 1.4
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


def _volume_material(name: str, sigma_a_mm, sigma_s_mm, g: float, mm_per_unit: float | None = None):
    """Homogeneous volume with RGB coefficients (1/mm → 1/unit) behind an index-matched (transparent) surface."""
    from .cycles_harness import empty_material

    mat, out = empty_material(name)
    nt = mat.node_tree
    sa = np.asarray(sigma_a_mm, float) * (mm_per_unit or MM_PER_UNIT)
    ss = np.asarray(sigma_s_mm, float) * (mm_per_unit or MM_PER_UNIT)
    absn = nt.nodes.new("ShaderNodeVolumeAbsorption")
    da = float(sa.max()) if sa.max() > 0 else 1.0
    absn.inputs["Density"].default_value = da
    absn.inputs["Color"].default_value = (*[float(1 - x / da) for x in sa], 1.0)
    sca = nt.nodes.new("ShaderNodeVolumeScatter")
    ds = float(ss.max())
    sca.inputs["Density"].default_value = ds
    sca.inputs["Color"].default_value = (*[float(x / ds) for x in ss], 1.0)
    sca.inputs["Anisotropy"].default_value = g
    add = nt.nodes.new("ShaderNodeAddShader")
    nt.links.new(absn.outputs[0], add.inputs[0])
    nt.links.new(sca.outputs[0], add.inputs[1])
    nt.links.new(add.outputs[0], out.inputs["Volume"])
    surf = nt.nodes.new("ShaderNodeBsdfTransparent")  # index-matched boundary (see layered_reference)
    nt.links.new(surf.outputs[0], out.inputs["Surface"])
    return mat


def layered_reference(epi: dict, derm: dict, thickness_mm: float, g: float, objects=None,
                      mm_per_unit: float | None = None) -> None:
    """(4) Ground truth: each skin object becomes an epidermis shell of the preset's thickness over a dermis
    volume, path traced in Cycles with 512 bounces. The surface is index-matched (transparent): a refractive
    Glass boundary blocks next-event estimation from inside the volume, and a Fresnel-weighted transparent
    boundary was measured wrong (2× the adding-doubling total on a flat slab), while the index-matched volume
    reproduces adding-doubling at n = 1 to ~4 %. The comparison therefore isolates subsurface transport: every
    model is baked for an index-matched surface and rendered without a specular layer (render_job).

    ``epi``/``derm``: {"sigma_a": rgb, "sigma_s": rgb} in 1/mm (per band).
    """
    bpy = _bpy()
    cy = bpy.context.scene.cycles
    # Cycles caps *all* bounces at max_bounces: the walk in a high-albedo dermis needs hundreds of events.
    cy.max_bounces = cy.volume_bounces = VOLUME_BOUNCES
    cy.transparent_max_bounces = 64
    scale = mm_per_unit or MM_PER_UNIT
    d_units = thickness_mm / scale
    epi_mat = _volume_material("Reference epidermis", epi["sigma_a"], epi["sigma_s"], g, scale)
    derm_mat = _volume_material("Reference dermis", derm["sigma_a"], derm["sigma_s"], g, scale)
    for obj in list(objects or skin_objects()):
        obj.data.materials.clear()
        obj.data.materials.append(epi_mat)
        shell = obj.modifiers.new("EpidermisShell", "SOLIDIFY")
        shell.thickness = d_units
        shell.offset = -1.0
        shell.use_even_offset = True
        shell.use_quality_normals = True
        inner = obj.copy()
        inner.data = obj.data.copy()
        inner.name = obj.name + " dermis"
        for m in list(inner.modifiers):
            if m.type == "SOLIDIFY":
                inner.modifiers.remove(m)
        disp = inner.modifiers.new("Inset", "DISPLACE")
        disp.direction = "NORMAL"
        disp.mid_level = 0.0
        disp.strength = -(d_units * 1.001)
        inner.data.materials.clear()
        inner.data.materials.append(derm_mat)
        bpy.context.scene.collection.objects.link(inner)
