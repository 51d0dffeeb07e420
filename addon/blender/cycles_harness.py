"""Headless Cycles (and EEVEE) measurements of subsurface scattering (needs bpy; imported lazily).

The radial-CDF recipe of blender.md §2: a thick slab lit by a sun of strength π
through a black annulus occluder with a hole of radius a just above the
surface (invisible to the camera), and a tiny orthographic camera on the beam
axis. By reciprocity the pixel value is C(a) = ∫₀^a R(r) 2πr dr, the energy the
subsurface lobe returns within radius a. Without the occluder the pixel is the
total diffuse reflectance. One point costs about 0.5 s at 4096 samples (±0.001).

EEVEE blurs subsurface light in screen space, so the 4-pixel radial-CDF camera cannot see it; the straight
shadow-edge recipe (:func:`render_edge` with ``engine="EEVEE"``) keeps the lit area in frame and measures it.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from .image_io import read_image as read_exr

#: Slab size (scene units) and offset of the measurement axis from the mesh diagonal (blender.md §2.2 pitfall 1).
SLAB_SIZE, SLAB_DEPTH, AXIS_OFFSET = 400.0, 100.0, (37.3, 11.1)
#: Height (mm) of the shadow-edge occluder above the slab: Cycles traces the shadow exactly; EEVEE's shadow map bias
#: swallowed an occluder 1e-4 mm above the surface (no shadow at all, measured), 0.5 mm casts a sharp one.
OCCLUDER_Z = {"CYCLES": 1e-4, "EEVEE": 0.5}


def eevee_engine_id() -> str:
    """EEVEE's engine id in the running Blender (``BLENDER_EEVEE_NEXT`` in 4.2–4.5, ``BLENDER_EEVEE`` again in 5.x)."""
    return "BLENDER_EEVEE_NEXT" if _bpy().app.version < (5, 0, 0) else "BLENDER_EEVEE"


def use_eevee(scene, samples: int) -> None:
    """Render ``scene`` with EEVEE at ``samples`` anti-aliasing samples, everything else at a new scene's defaults
    (what an artist has), except what a measurement must pin: no soft-shadow filtering (the sun's Filter radius 0,
    set on the light) and the Standard view transform (set by :func:`reset_scene`)."""
    scene.render.engine = eevee_engine_id()
    scene.eevee.taa_render_samples = int(samples)


def _bpy():
    import bpy

    return bpy


def reset_scene(samples: int = 4096, seed: int = 0):
    """Empty scene set up for measurements: Cycles CPU, no denoise/adaptive/clamps/glossy filter, box filter."""
    bpy = _bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    cy = sc.cycles
    cy.device = "CPU"
    cy.samples = samples
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.seed = seed
    cy.use_animated_seed = False
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 1.0
    cy.max_bounces = 4
    cy.blur_glossy = 0.0  # "Filter Glossy" (default 1) roughens a glass boundary after a volume bounce: the glass
    # reference then lost 27 % of its light; unbiased here
    sc.view_settings.view_transform = "Standard"
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_depth = "32"
    sc.world = uniform_world("black", (0.0, 0.0, 0.0))
    return sc


def new_material(name: str):
    """``bpy.data.materials.new`` with its node tree in every version (4.x makes a node-less material until
    ``use_nodes`` is set; 5.x always has nodes and deprecates the property)."""
    from ...nodes.skin_group import ensure_node_tree

    mat = _bpy().data.materials.new(name)
    ensure_node_tree(mat)
    return mat


def uniform_world(name: str, rgb, strength: float = 1.0):
    """A world that emits ``rgb`` × ``strength`` everywhere, in every Blender version.

    ``World.color`` is only the viewport colour where the world has a node tree (always in 5.x): the
    Background node keeps its own default (0.05 grey, strength 1), which had lit every measurement with
    ~5 % ambient light. Both are set here.
    """
    bpy = _bpy()
    world = bpy.data.worlds.new(name)
    world.color = tuple(rgb)
    if getattr(world, "node_tree", None) is None and hasattr(world, "use_nodes"):
        world.use_nodes = True  # 4.x: a node-less world would also render world.color, but keep one path
    for node in world.node_tree.nodes:
        if node.type == "BACKGROUND":
            node.inputs["Color"].default_value = (*rgb, 1.0)
            node.inputs["Strength"].default_value = strength
    return world


def _box(name: str, size: float, depth: float, offset: tuple[float, float]):
    bpy = _bpy()
    import bmesh

    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    for v in bm.verts:
        v.co.x = v.co.x * size - offset[0]
        v.co.y = v.co.y * size - offset[1]
        v.co.z = (v.co.z - 0.5) * depth
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _occluder(name: str, verts, faces):
    """A black, camera-invisible mesh just above the slab that blocks the sun (and the exit light under it)."""
    bpy = _bpy()
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.visible_camera = False
    mat = new_material(name + "_black")
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0, 0, 0, 1)
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    obj.data.materials.append(mat)
    return obj


def _annulus(name: str, inner: float, outer: float, z: float, segments: int = 512):
    ang = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    verts = [(inner * math.cos(t), inner * math.sin(t), z) for t in ang] + [
        (outer * math.cos(t), outer * math.sin(t), z) for t in ang]
    faces = [(i, (i + 1) % segments, segments + (i + 1) % segments, segments + i) for i in range(segments)]
    return _occluder(name, verts, faces)


def empty_material(name: str):
    """A new material with only a Material Output node; returns (material, output node)."""
    mat = new_material(name)
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    return mat, nt.nodes.new("ShaderNodeOutputMaterial")


def sss_node_material(name: str, method: str, albedo, radius, ior: float = 1.4, roughness: float = 1.0,
                      anisotropy: float = 0.0):
    """A material whose surface is one Subsurface Scattering node (no specular layer)."""
    mat, out = empty_material(name)
    nt = mat.node_tree
    sss = nt.nodes.new("ShaderNodeSubsurfaceScattering")
    sss.falloff = method
    set_sss_inputs(sss, albedo, radius, ior, roughness, anisotropy)
    nt.links.new(sss.outputs[0], out.inputs["Surface"])
    return mat


def principled_lobe_material(name: str, method: str, albedo, radius, ior: float = 1.4, roughness: float = 0.4,
                             specular_level: float = 0.5):
    """A Principled BSDF set up like one lobe of the node group: Subsurface Weight 1, Base Color ``albedo``,
    Radius ``radius`` (Scale 1), IOR and Subsurface IOR ``ior``, the skin's specular layer on top."""
    mat = new_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.subsurface_method = method
    _input(bsdf, "Base Color").default_value = (*[float(x) for x in np.broadcast_to(albedo, 3)], 1.0)
    _input(bsdf, "Subsurface Weight").default_value = 1.0
    _input(bsdf, "Subsurface Scale").default_value = 1.0
    _input(bsdf, "Subsurface Radius").default_value = tuple(float(x) for x in np.broadcast_to(radius, 3))
    _input(bsdf, "IOR").default_value = ior
    _input(bsdf, "Subsurface IOR").default_value = ior
    _input(bsdf, "Roughness").default_value = roughness
    _input(bsdf, "Specular IOR Level").default_value = specular_level
    return mat


def specular_twin_material(name: str, ior: float = 1.4, roughness: float = 0.4, specular_level: float = 0.5):
    """The specular layer alone (Base Color black, no subsurface): what a skin material adds on top of its
    subsurface light, rendered separately so a measurement can subtract it."""
    mat = new_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    _input(bsdf, "Base Color").default_value = (0.0, 0.0, 0.0, 1.0)
    _input(bsdf, "Subsurface Weight").default_value = 0.0
    _input(bsdf, "IOR").default_value = ior
    _input(bsdf, "Roughness").default_value = roughness
    _input(bsdf, "Specular IOR Level").default_value = specular_level
    return mat


def _input(node, name: str):
    for sock in node.inputs:  # by iteration: unavailable sockets raise KeyError on lookup (blender.md §2.2)
        if sock.name == name:
            return sock
    raise KeyError(name)


def set_sss_inputs(node, albedo, radius, ior, roughness, anisotropy) -> None:
    a = tuple(float(x) for x in np.broadcast_to(albedo, 3))
    r = tuple(float(x) for x in np.broadcast_to(radius, 3))
    _input(node, "Color").default_value = (*a, 1.0)
    _input(node, "Scale").default_value = 1.0
    _input(node, "Radius").default_value = r
    _input(node, "IOR").default_value = ior
    _input(node, "Roughness").default_value = roughness
    _input(node, "Anisotropy").default_value = anisotropy


@dataclass
class CdfRig:
    """A reusable measurement scene: change the material inputs and the hole radius between renders."""

    scene: object
    slab: object
    material: object
    occluder: object | None
    path: str

    def render(self) -> np.ndarray:
        """Mean RGB of the 4×4 pixels (the CDF at the current hole radius, or the total without occluder)."""
        bpy = _bpy()
        self.scene.render.filepath = self.path
        bpy.ops.render.render(write_still=True)
        return read_exr_mean(self.path)

    def render_with(self, material) -> np.ndarray:
        """Render with ``material`` on the slab instead (then put the slab's own material back)."""
        self.slab.data.materials[0] = material
        try:
            return self.render()
        finally:
            self.slab.data.materials[0] = self.material

    def set_hole(self, a: float | None) -> None:
        bpy = _bpy()
        if self.occluder is not None:
            mesh = self.occluder.data
            bpy.data.objects.remove(self.occluder)
            bpy.data.meshes.remove(mesh)
            self.occluder = None
        if a is not None:
            self.occluder = _annulus("occluder", a, 4.0 * SLAB_SIZE, 1e-4)


def _slab_scene(samples: int, seed: int, resolution: tuple[int, int], material, ortho_scale: float,
                sun: bool = True, engine: str = "CYCLES"):
    """A thick slab with ``material`` seen from above by an orthographic camera ``ortho_scale`` wide, optionally
    under a sun of strength π (a white Lambertian surface renders 1), rendered by ``engine`` (CYCLES or EEVEE);
    returns (scene, slab)."""
    bpy = _bpy()
    sc = reset_scene(samples, seed)
    if engine == "EEVEE":
        use_eevee(sc, samples)
    sc.render.resolution_x, sc.render.resolution_y = resolution
    slab = _box("slab", SLAB_SIZE, SLAB_DEPTH, AXIS_OFFSET)
    slab.data.materials.append(material() if callable(material) else material)
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = ortho_scale
    cam = bpy.data.objects.new("cam", cam_data)
    cam.location = (0, 0, 50)
    sc.collection.objects.link(cam)
    sc.camera = cam
    if sun:
        sun_data = bpy.data.lights.new("sun", "SUN")
        sun_data.energy = math.pi
        sun_data.angle = 0.0
        if hasattr(sun_data, "shadow_filter_radius"):  # EEVEE's shadow-map filtering (default 1) blurs the edge
            sun_data.shadow_filter_radius = 0.0
        sc.collection.objects.link(bpy.data.objects.new("sun", sun_data))
    return sc, slab


def cdf_rig(make_material, samples: int = 4096, seed: int = 0) -> CdfRig:
    """Build the measurement scene; ``make_material()`` is called after the reset and gives the slab's material."""
    sc, slab = _slab_scene(samples, seed, (4, 4), make_material, 0.002)
    material = slab.data.materials[0]
    path = os.path.join(tempfile.mkdtemp(prefix="mls_cdf_"), "cdf.exr")
    return CdfRig(sc, slab, material, None, path)


def view_response(make_material, angles_deg, samples: int = 1024, seed: int = 0, size: int = 16) -> np.ndarray:
    """Mean RGB (len(angles), 3) a thick slab renders under a uniform white world, seen by an orthographic camera
    ``angles_deg`` from its normal (1 scene unit = 1 mm; the slab is 2 m wide, 0.2 m deep).

    A Lambertian surface renders its albedo at every angle here; Cycles' random walk does not (its walk starts along
    the refracted view ray, so a grazing view starts it shallow and more light finds the way out): the ratio to the
    normal view is what a BRDF-only stand-in misses.
    """
    bpy = _bpy()
    sc = reset_scene(samples, seed)
    sc.world = uniform_world("white", (1.0, 1.0, 1.0))
    sc.render.resolution_x = sc.render.resolution_y = size
    slab = _box("slab", 2000.0, 200.0, AXIS_OFFSET)
    slab.data.materials.append(make_material())
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 10.0
    cam = bpy.data.objects.new("cam", cam_data)
    sc.collection.objects.link(cam)
    sc.camera = cam
    path = os.path.join(tempfile.mkdtemp(prefix="mls_view_"), "view.exr")
    sc.render.filepath = path
    out = []
    for angle in angles_deg:
        t = math.radians(float(angle))
        cam.location = (0.0, -50.0 * math.sin(t), 50.0 * math.cos(t))
        cam.rotation_euler = (t, 0.0, 0.0)
        bpy.ops.render.render(write_still=True)
        out.append(read_exr_mean(path))
    return np.array(out)


def _half_plane(name: str, size: float, z: float):
    """A black occluder over x < 0 (invisible to the camera): the shadow edge lies on the y axis."""
    return _occluder(name, [(-size, -size, z), (0.0, -size, z), (0.0, size, z), (-size, size, z)], [(0, 1, 2, 3)])


def render_edge(make_material, make_highlight=None, half_width_mm: float = 10.5, columns: int = 420,
                rows: int = 16, samples: int = 256, seed: int = 0, engine: str = "CYCLES",
                setup=None, strip: tuple[int, int] = (0, 0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exitance across a straight shadow edge (1 scene unit = 1 mm): a thick slab under a sun of strength π
    whose light is blocked over x < 0 by an occluder just above the surface, seen by an orthographic camera
    ``2 × half_width_mm`` wide, ``columns`` × ``rows`` pixels; a white Lambertian surface renders 1 on the lit side.

    ``make_highlight()`` (the same surface's specular layer alone; like ``make_material``, called after the scene
    reset, which frees every earlier datablock) is rendered too and subtracted per pixel.
    ``strip`` (columns, rows), Cycles only: a second frame of the middle ``strip[0]`` columns (the same pixels)
    with ``strip[1]`` rows of its own seed, whose rows join the first frame's there: near the edge a bin holds one
    or two columns, so its noise is what rows buy, while far out a bin averages dozens of columns.
    Returns (pixel centres x (columns,) mm, column means (3, columns), their noise (3, columns): the spread of the
    rows, which see the same x, over √rows).

    ``engine="EEVEE"``: the frame is rendered by EEVEE (``samples`` anti-aliasing samples) and only its middle
    half of rows is used: EEVEE's screen-space blur loses the samples that fall outside the frame, so the rows
    near the top and bottom render up to ~30 % less light just outside the edge (measured, radius 1 mm at
    0.05 mm per pixel); keep the frame taller than the blur (``rows`` × pixel size ≳ 2 × Radius).
    ``setup(scene)``, if given, is called once the scene is built (to change a setting before rendering).
    """
    bpy = _bpy()
    if engine not in OCCLUDER_Z:
        raise ValueError(f"engine must be one of {', '.join(OCCLUDER_Z)}, got {engine!r}")
    strip_columns, strip_rows = strip
    if strip_columns and (engine != "CYCLES" or (columns - strip_columns) % 2 or not 0 < strip_columns < columns
                          or strip_rows < 2):
        raise ValueError(f"strip must be (columns < {columns} of the same parity, rows ≥ 2) in Cycles, got {strip!r}")
    pixel = 2.0 * half_width_mm / columns
    sc, slab = _slab_scene(samples, seed, (columns, rows), make_material, 2.0 * half_width_mm, engine=engine)
    sc.camera.data.sensor_fit = "HORIZONTAL"  # ortho_scale is the frame's width, whichever side is longer
    _half_plane("occluder", 4.0 * SLAB_SIZE, OCCLUDER_Z[engine])
    if setup is not None:
        setup(sc)
    path = os.path.join(tempfile.mkdtemp(prefix="mls_edge_"), "edge.exr")
    sc.render.filepath = path
    material = slab.data.materials[0]
    highlight = make_highlight() if make_highlight is not None else None

    def frame():
        """The material's frame less its highlight's, as (3, rows, columns)."""
        slab.data.materials[0] = material
        bpy.ops.render.render(write_still=True)
        img = read_exr(path)[..., :3]
        if highlight is not None:
            slab.data.materials[0] = highlight
            bpy.ops.render.render(write_still=True)
            img = img - read_exr(path)[..., :3]
        return np.transpose(img, (2, 0, 1))

    img = frame()
    if engine == "EEVEE":
        img = img[:, rows // 4: rows - rows // 4]
    x = -half_width_mm + (np.arange(columns) + 0.5) * pixel
    mean, noise = img.mean(axis=1), img.std(axis=1, ddof=1) / math.sqrt(img.shape[1])
    if strip_columns:
        sc.render.resolution_x, sc.render.resolution_y = strip_columns, strip_rows
        sc.camera.data.ortho_scale = strip_columns * pixel
        sc.cycles.seed = seed + 7919  # rows of their own
        mid = slice((columns - strip_columns) // 2, (columns + strip_columns) // 2)
        both = np.concatenate([img[..., mid], frame()], axis=1)
        mean[:, mid], noise[:, mid] = both.mean(axis=1), both.std(axis=1, ddof=1) / math.sqrt(both.shape[1])
    return x, mean, noise


def white_world_slab(samples: int, name: str = "slab"):
    """(scene, slab) for directional-albedo renders: a flat slab (its top subdivided so the vertex normals point
    along z) under a uniform white world, 8 × 8 px; add the material and a camera (:func:`albedo_camera`)."""
    bpy = _bpy()
    import bmesh

    sc = reset_scene(samples, 1)
    sc.world = uniform_world("white", (1.0, 1.0, 1.0))
    sc.render.resolution_x = sc.render.resolution_y = 8
    slab = _box(name, SLAB_SIZE, SLAB_DEPTH, AXIS_OFFSET)
    bm = bmesh.new()
    bm.from_mesh(slab.data)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=3, use_grid_fill=True)
    bm.to_mesh(slab.data)
    bm.free()
    bpy.context.view_layer.update()
    return sc, slab


def albedo_camera(sc, slab, view_deg: float = 0.0, distance: float = 60.0) -> None:
    """An orthographic camera (1 unit across) on the slab's top centre, ``view_deg`` from its normal."""
    bpy = _bpy()
    import mathutils

    top = max((slab.matrix_world @ v.co).z for v in slab.data.vertices)
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type, cam_data.ortho_scale = "ORTHO", 1.0
    cam = bpy.data.objects.new("cam", cam_data)
    target = mathutils.Vector((0.0, 0.0, top))
    t = math.radians(view_deg)
    cam.location = target + distance * mathutils.Vector((math.sin(t), 0.0, math.cos(t)))
    cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
    sc.collection.objects.link(cam)
    sc.camera = cam


def mean_over_seeds(sc, seeds=(1, 2)) -> np.ndarray:
    """Mean pixel (RGB) of the scene rendered once per seed, averaged over the seeds."""
    bpy = _bpy()
    vals = []
    for seed in seeds:
        sc.cycles.seed = seed
        sc.render.filepath = os.path.join(tempfile.mkdtemp(prefix="mls_albedo_"), "slab.exr")
        bpy.ops.render.render(write_still=True)
        vals.append(read_exr_mean(sc.render.filepath))
    return np.mean(vals, axis=0)


def read_exr_mean(path: str) -> np.ndarray:
    """Mean RGB of an EXR (OpenImageIO)."""
    return read_exr(path)[..., :3].reshape(-1, 3).mean(axis=0)


def measure_baked_cdf(bake_json: dict, radii_mm, seeds=(1, 2), samples: int = 2048, lookups: dict | None = None,
                      maps: tuple[float, float] | None = None, roughness: float = 0.4, specular: bool = True):
    """Render a baked Multilayer Skin group with the radial-CDF recipe (1 scene unit = 1 mm).

    The group is rendered as built (``specular``: its specular layer on, at ``roughness``); the highlight, which
    lands in the camera pixel, is measured on its own with :func:`specular_twin_material` and subtracted, so what
    is returned is the subsurface light the artist's material renders. ``specular=False`` switches the layer off
    instead (Specular IOR Level 0, which also makes the walk's entry index 1.01). ``radii_mm`` may hold ``None``
    for the total (no occluder). ``lookups`` (the bake's lookup curves) and ``maps`` (Melanin Map, Hemoglobin Map
    values, as a uniform texture would feed them) render a texel of a mapped skin. Returns (mean CDF (3, n), noise
    estimate (3, n) from the seed-to-seed spread).
    """
    from ...nodes.skin_group import apply_to_material

    def make():
        mat = new_material("baked")
        node = apply_to_material(mat, bake_json, lookups, roughness, 1.0)
        if maps is not None:
            node.inputs["Melanin Map"].default_value, node.inputs["Hemoglobin Map"].default_value = maps
        if not specular:
            for inner in node.node_tree.nodes:
                if inner.bl_idname == "ShaderNodeBsdfPrincipled":
                    _input(inner, "Specular IOR Level").default_value = 0.0
        return mat

    runs = []
    for seed in seeds:
        rig = cdf_rig(make, samples=samples, seed=seed)
        highlight = 0.0
        if specular:
            rig.set_hole(None)
            highlight = rig.render_with(specular_twin_material("highlight", float(bake_json["lobes"][0]["ior"]),
                                                               roughness))
        vals = []
        for a in radii_mm:
            rig.set_hole(None if a is None else float(a))
            vals.append(rig.render() - highlight)
        runs.append(np.array(vals).T)
    runs = np.array(runs)
    noise = runs.std(axis=0, ddof=1) if len(seeds) > 1 else np.zeros_like(runs[0])
    return runs.mean(axis=0), noise


def specular_albedo(ior: float = 1.4, roughness: float = 0.4, samples: int = 1024, seed: int = 0) -> float:
    """What Cycles' Principled specular layer reflects of a uniform white world seen along the normal: by
    reciprocity its directional albedo E(μ = 1), the light the layer keeps from entering the skin."""
    bpy = _bpy()
    sc, _ = _slab_scene(samples, seed, (4, 4), lambda: specular_twin_material("highlight", ior, roughness), 0.002,
                        sun=False)
    sc.world = uniform_world("white", (1.0, 1.0, 1.0))
    path = os.path.join(tempfile.mkdtemp(prefix="mls_spec_"), "spec.exr")
    sc.render.filepath = path
    bpy.ops.render.render(write_still=True)
    return float(read_exr_mean(path).mean())


def measure_baked_edge(bake_json: dict, engine: str = "EEVEE", half_width_mm: float = 4.0, columns: int = 64,
                       rows: int = 64, samples: int = 32, roughness: float = 0.4, seed: int = 0):
    """Render a baked Multilayer Skin material (as :func:`addon.nodes.skin_group.apply_to_material` builds it, both
    Material Outputs included) across a straight shadow edge in ``engine``, its highlight subtracted (1 scene unit =
    1 mm); returns :func:`render_edge`'s (x, E, noise). In EEVEE the material renders the group's EEVEE output."""
    from ...nodes.skin_group import apply_to_material

    def make():
        mat = new_material("baked")
        apply_to_material(mat, bake_json, None, roughness, 1.0)
        return mat

    ior = float((bake_json.get("lobes") or bake_json["eevee"]["lobes"])[0]["ior"])
    return render_edge(make, lambda: specular_twin_material("highlight", ior, roughness), half_width_mm, columns,
                       rows, samples, seed, engine=engine)
