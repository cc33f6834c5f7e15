# Blender Cycles as a peer baker: bakes the irradiance of a GLB's TEXCOORD_1 atlas, in radbake's
# units (W/m^2, docs/units.md), so that radbake_converge --compare can measure it against the
# same reference as radbake's own bakes. Run by tests/bench/run_peer.sh, never by the tests.
#
#   blender -b --factory-startup --python-exit-code 1 -P tests/bench/cycles_bake.py -- \
#       --scene SCENE.glb --resolution 256 --samples 1024 --out irradiance.exr [--seed 0] [--threads 2] [--supersample 4]
#   blender -b --factory-startup --python-exit-code 1 -P tests/bench/cycles_bake.py -- --self-check
#
# What it takes from the scene, and why:
# - The lightmap UVs are TEXCOORD_1. Blender's importer only reads TEXCOORD_0, 1, ... in a row,
#   so the GLB is rewritten with TEXCOORD_1 as TEXCOORD_0 before import.
# - Materials are rebuilt from the glTF JSON: a Lambertian of baseColorFactor, and on the front
#   face only an emission of radiance emissiveFactor x emissiveStrength. radbake's single-sided
#   surface has no back (it absorbs), while Cycles shades and emits on both faces; the back here
#   is black. Textures and doubleSided are refused: radbake sums a two-sided texel over both
#   faces, which a Cycles bake of one face cannot give.
# - Lights are imported in the importer's COMPAT mode, which keeps glTF's numbers as radbake reads
#   them: a sun of E W/m^2, a point light of 4 pi I W. Their radii are set to 0.
# - Shading normals are the faces' own (flat), as radbake's elements use the triangles' planes.
# - Cycles' "Diffuse" bake with the direct and indirect passes and no colour is the light a white
#   Lambertian would reflect, H / pi: it is multiplied by pi here.
# - Bounces are unlimited in practice (1024 with Russian roulette) and no clamping: the defaults
#   (4 diffuse bounces, indirect clamp 10) would bias the answer low.
# --self-check bakes three analytic cases (a square emitter, a sun, a point light over a plane,
# direct light only) and fails unless each matches its closed form; run it before trusting a
# new Blender version.
import argparse
import json
import math
import os
import struct
import sys
import tempfile
import time

import bpy
import numpy as np


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="cycles_bake.py")
    p.add_argument("--scene", help="GLB with TEXCOORD_1 lightmap UVs (radbake's scene.glb, or a scene's own)")
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", help="irradiance EXR to write (W/m^2, RGBA float)")
    p.add_argument("--direct-only", action="store_true", help="bake direct light only")
    p.add_argument("--supersample", type=int, default=1,
                   help="bake S x S pixels per texel with no margin and give each texel the mean of its pixels that lie on a "
                        "triangle (for references: an element's value is the mean over its pieces)")
    p.add_argument("--self-check", action="store_true", help="check the units against analytic cases and exit")
    a = p.parse_args(argv)
    if not a.self_check and not (a.scene and a.out):
        p.error("--scene and --out are required (or --self-check)")
    return a


def read_glb(path):
    with open(path, "rb") as f:
        data = f.read()
    magic, version, _ = struct.unpack_from("<III", data, 0)
    if magic != 0x46546C67 or version != 2:
        raise SystemExit(f"{path}: not a GLB 2.0 file")
    json_len, json_type = struct.unpack_from("<II", data, 12)
    if json_type != 0x4E4F534A:
        raise SystemExit(f"{path}: first chunk is not JSON")
    doc = json.loads(data[20:20 + json_len])
    rest = data[20 + json_len:]
    return doc, rest


def write_glb(path, doc, rest):
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    with open(path, "wb") as f:
        f.write(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)


def lightmap_as_first_uv(doc, path):
    """The GLB's TEXCOORD_1 becomes its only UV set, so the importer reads it."""
    for m, mesh in enumerate(doc.get("meshes", [])):
        for p, prim in enumerate(mesh["primitives"]):
            attrs = prim["attributes"]
            if "TEXCOORD_1" not in attrs:
                raise SystemExit(f"{path}: meshes[{m}].primitives[{p}] has no TEXCOORD_1 (bake it with radbake first and use its scene.glb)")
            for k in [k for k in attrs if k.startswith("TEXCOORD_")]:
                if k != "TEXCOORD_1":
                    del attrs[k]
            attrs["TEXCOORD_0"] = attrs.pop("TEXCOORD_1")
    for i, mat in enumerate(doc.get("materials", [])):
        pbr = mat.get("pbrMetallicRoughness", {})
        if "baseColorTexture" in pbr or "emissiveTexture" in mat:
            raise SystemExit(f"{path}: materials[{i}] ({mat.get('name')}) has a texture, which this bench does not bake")
        if mat.get("doubleSided"):
            raise SystemExit(f"{path}: materials[{i}] ({mat.get('name')}) is doubleSided, which a one-face Cycles bake cannot match")


def lambert_material(name, rho, emission):
    """Diffuse rho on both faces' front, emission only on the front, black behind."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    diffuse = nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (*rho, 1.0)
    front = diffuse.outputs["BSDF"]
    if max(emission) > 0:
        glow = nodes.new("ShaderNodeEmission")
        glow.inputs["Color"].default_value = (*emission, 1.0)
        glow.inputs["Strength"].default_value = 1.0
        add = nodes.new("ShaderNodeAddShader")
        links.new(front, add.inputs[0])
        links.new(glow.outputs["Emission"], add.inputs[1])
        front = add.outputs["Shader"]
    back = nodes.new("ShaderNodeBsdfDiffuse")
    back.inputs["Color"].default_value = (0, 0, 0, 1)
    geometry = nodes.new("ShaderNodeNewGeometry")
    mix = nodes.new("ShaderNodeMixShader")
    links.new(geometry.outputs["Backfacing"], mix.inputs["Fac"])
    links.new(front, mix.inputs[1])
    links.new(back.outputs["BSDF"], mix.inputs[2])
    links.new(mix.outputs["Shader"], out.inputs["Surface"])
    return mat


def gltf_material(mat_json):
    pbr = mat_json.get("pbrMetallicRoughness", {})
    rho = pbr.get("baseColorFactor", [1, 1, 1, 1])[:3]
    strength = mat_json.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    emission = [c * strength for c in mat_json.get("emissiveFactor", [0, 0, 0])]
    return rho, emission


def set_up_cycles(samples, seed, threads, direct_only, margin=2):
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = seed
    c.use_denoising = False
    c.use_adaptive_sampling = False  # on by default; it would stop each texel at its own noise level
    c.max_bounces = 1024
    c.diffuse_bounces = 0 if direct_only else 1024
    c.glossy_bounces = c.transmission_bounces = c.volume_bounces = c.transparent_max_bounces = 0
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.caustics_reflective = c.caustics_refractive = False
    scene.render.threads_mode = "FIXED"
    scene.render.threads = threads
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    scene.world = world
    bake = scene.render.bake
    bake.margin = margin
    bake.use_clear = True


def flat_shading(obj):
    mesh = obj.data
    if mesh.has_custom_normals:
        bpy.context.view_layer.objects.active = obj
        bpy.ops.mesh.customdata_custom_splitnormals_clear()
    for poly in mesh.polygons:
        poly.use_smooth = False


def bake_irradiance(obj, resolution, direct_only):
    """Bakes the Diffuse pass of obj (its materials each get the target image) and returns H, rows top first."""
    image = bpy.data.images.new("lightmap", resolution, resolution, alpha=True, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    for slot in obj.material_slots:
        nodes = slot.material.node_tree.nodes
        node = nodes.new("ShaderNodeTexImage")
        node.image = image
        nodes.active = node
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    passes = {"DIRECT"} if direct_only else {"DIRECT", "INDIRECT"}  # no COLOR: the light, not the albedo times it
    start = time.perf_counter()
    bpy.ops.object.bake(type="DIFFUSE", pass_filter=passes, target="IMAGE_TEXTURES")
    seconds = time.perf_counter() - start
    pixels = np.array(image.pixels[:], dtype=np.float32).reshape(resolution, resolution, 4)[::-1].copy()
    pixels[..., :3] *= math.pi
    return pixels, seconds, image


def save_exr(image, pixels, path):
    image.pixels.foreach_set(pixels[::-1].ravel())
    image.filepath_raw = path
    image.file_format = "OPEN_EXR"
    image.save()


def bake_scene(a):
    doc, rest = read_glb(a.scene)
    lightmap_as_first_uv(doc, a.scene)
    with tempfile.TemporaryDirectory() as tmp:
        staged = os.path.join(tmp, "scene.glb")
        write_glb(staged, doc, rest)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        start = time.perf_counter()
        bpy.ops.import_scene.gltf(filepath=staged, convert_lighting_mode="COMPAT", import_shading="FLAT")
        import_s = time.perf_counter() - start
    by_name = {m.get("name"): m for m in doc.get("materials", [])}
    if len(by_name) != len(doc.get("materials", [])):
        raise SystemExit(f"{a.scene}: material names are not unique, so they cannot be matched after import")
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    for obj in meshes:
        flat_shading(obj)
        for slot in obj.material_slots:
            if slot.material is None:
                raise SystemExit(f"{a.scene}: {obj.name} has a primitive with no material (the bench needs one per primitive)")
            # The importer names each material as the glTF does (with Blender's .001 for a repeat).
            name = slot.material.name.rsplit(".", 1)[0] if slot.material.name not in by_name else slot.material.name
            rho, emission = gltf_material(by_name[name])
            slot.material = lambert_material(name + " (bench)", rho, emission)
    for light in [o.data for o in bpy.context.scene.objects if o.type == "LIGHT"]:
        if light.type == "SPOT":
            raise SystemExit(f"{a.scene}: spot lights fade by a different curve in Blender than in glTF; not benched")
        light.shadow_soft_size = 0.0
        if light.type == "SUN":
            light.angle = 0.0
    # One object, so one bake writes every chart of the atlas.
    bpy.ops.object.select_all(action="DESELECT")
    for obj in meshes:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = meshes[0]
    if len(meshes) > 1:
        bpy.ops.object.join()
    s = a.supersample
    set_up_cycles(a.samples, a.seed, a.threads, a.direct_only, margin=2 if s == 1 else 0)
    pixels, bake_s, image = bake_irradiance(bpy.context.view_layer.objects.active, a.resolution * s, a.direct_only)
    if s > 1:
        # A texel at a chart's edge has its centre off the chart. At one pixel per texel Cycles
        # fills it from the nearest baked pixel (its margin), which in a tightly packed atlas may
        # be another chart's. Here it is the mean of its own pixels on a triangle (no margin:
        # unbaked pixels keep alpha 0); a texel with none keeps alpha 0, and radbake_converge
        # leaves it out.
        blocks = pixels.reshape(a.resolution, s, a.resolution, s, 4)
        baked = (blocks[..., 3] > 0).astype(np.float32)
        count = baked.sum(axis=(1, 3))
        total = (blocks[..., :3] * baked[..., None]).sum(axis=(1, 3))
        pixels = np.zeros((a.resolution, a.resolution, 4), dtype=np.float32)
        pixels[..., :3] = total / np.maximum(count, 1)[..., None]
        pixels[..., 3] = (count > 0).astype(np.float32)
        image = bpy.data.images.new("lightmap_texels", a.resolution, a.resolution, alpha=True, float_buffer=True)
        image.colorspace_settings.name = "Non-Color"
    save_exr(image, pixels, a.out)
    print(json.dumps({"scene": a.scene, "samples": a.samples, "seed": a.seed, "threads": a.threads, "resolution": a.resolution, "supersample": s,
                      "import_s": round(import_s, 3), "bake_s": round(bake_s, 3), "out": a.out}), flush=True)


# --- the analytic self-check -------------------------------------------------------------------

def polygon_irradiance(point, normal, corners, radiance):
    """Irradiance at point from a Lambertian polygon of uniform radiance (Lambert's contour formula)."""
    total = 0.0
    for i in range(len(corners)):
        a = np.asarray(corners[i]) - point
        b = np.asarray(corners[(i + 1) % len(corners)]) - point
        cross = np.cross(a, b)
        angle = math.atan2(np.linalg.norm(cross), np.dot(a, b))
        total += angle * np.dot(normal, cross / np.linalg.norm(cross))
    return radiance * abs(total) / 2


def self_check():
    n, half = 32, 1.0
    failures = []
    cases = {
        "square emitter": dict(kind="emitter", radiance=10.0, size=0.5, height=1.0),
        "sun": dict(kind="SUN", strength=3.0, tilt_deg=30.0),
        "point": dict(kind="POINT", power=100.0, at=(0.3, 0.2, 1.0)),
    }
    for label, case in cases.items():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.mesh.primitive_plane_add(size=2 * half)
        plane = bpy.context.active_object
        plane.data.materials.append(lambert_material("floor", (1, 1, 1), (0, 0, 0)))
        if case["kind"] == "emitter":
            s = case["size"] / 2
            bpy.ops.mesh.primitive_plane_add(size=case["size"], location=(0, 0, case["height"]))
            lamp = bpy.context.active_object
            lamp.rotation_euler = (math.pi, 0, 0)  # facing down
            lamp.data.materials.append(lambert_material("lamp", (0, 0, 0), (case["radiance"],) * 3))
            corners = [(-s, -s, case["height"]), (s, -s, case["height"]), (s, s, case["height"]), (-s, s, case["height"])]
            truth = lambda p: polygon_irradiance(p, np.array([0, 0, 1.0]), corners, case["radiance"])
        elif case["kind"] == "SUN":
            data = bpy.data.lights.new("sun", "SUN")
            data.energy, data.angle = case["strength"], 0.0
            obj = bpy.data.objects.new("sun", data)
            obj.rotation_euler = (math.radians(case["tilt_deg"]), 0, 0)
            bpy.context.scene.collection.objects.link(obj)
            truth = lambda p: case["strength"] * math.cos(math.radians(case["tilt_deg"]))
        else:
            data = bpy.data.lights.new("point", "POINT")
            data.energy, data.shadow_soft_size = case["power"], 0.0
            obj = bpy.data.objects.new("point", data)
            obj.location = case["at"]
            bpy.context.scene.collection.objects.link(obj)
            at = np.asarray(case["at"])
            truth = lambda p: case["power"] / (4 * math.pi) * (at[2] - p[2]) / np.linalg.norm(at - p) ** 3
        set_up_cycles(1024 if case["kind"] == "emitter" else 16, 0, 2, direct_only=True)
        pixels, _, _ = bake_irradiance(plane, n, direct_only=True)
        # Row 0 of pixels is the image's top: v near 1, the plane's +y edge.
        baked, expected = [], []
        for row in range(n):
            for col in range(n):
                u, v = (col + 0.5) / n, 1 - (row + 0.5) / n
                p = np.array([-half + 2 * half * u, -half + 2 * half * v, 0.0])
                baked.append(pixels[row, col, :3].mean())
                expected.append(truth(p))
        baked, expected = np.array(baked), np.array(expected)
        ratio = baked.sum() / expected.sum()
        rms = math.sqrt(((baked - expected) ** 2).sum() / (expected ** 2).sum())
        ok = abs(ratio - 1) < 0.01 and rms < 0.03
        print(f"self-check {label}: baked/analytic mean {ratio:.4f}, relative RMS {rms:.4f}: {'ok' if ok else 'FAILED'}", flush=True)
        if not ok:
            failures.append(label)
    if failures:
        raise SystemExit("self-check failed: " + ", ".join(failures))


if __name__ == "__main__":
    args = parse_args()
    if args.self_check:
        self_check()
    else:
        bake_scene(args)
