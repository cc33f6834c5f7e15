#!/usr/bin/env python3
"""Convert the original Cornell box OBJ into a glTF 2.0 binary (GLB).

Usage:
    python3 scenes/make_cornell_box.py [OBJ] [OUT.glb]
    python3 scenes/make_cornell_box.py --check [FILE.glb]

Defaults: OBJ = /work/shared/data/cornell_box/cornell_box.obj,
          OUT = cornell_box.glb next to this script.

Python 3 standard library only. The output is deterministic (same bytes on
every run). After writing, the GLB is re-read by an independent reader
(verify_glb) that checks the container, the accessors and the winding, and
prints the triangle count per node and the area per material.

Conversion rules:
  * OBJ positions are millimetres; glTF is metres: every position is scaled
    by 0.001. Axes are kept (y is up in the data, as in glTF).
  * Each polygon is triangulated as a fan (0,1,2),(0,2,3),... keeping the
    OBJ winding. glTF front faces are counter-clockwise, so every kept face's
    normal must point into the box (or out of a block); the script checks
    this and exits non-zero if any face does not.
  * One mesh (one indexed triangle primitive) and one node per OBJ object
    that has faces, named after the object. front_wall has its face
    commented out in the OBJ, so it gets no mesh: the box is open at the
    front, as in the original.
  * The floor object also holds two faces that are the blocks' footprints
    (f 8 7 6 5 and f 12 11 10 9), facing -y down into the floor. They are the
    blocks' bottoms, which no light can reach, so they are dropped (detected
    as faces of the floor object whose normal points -y).
  * The .mtl file is not used (it is not shipped); materials are defined
    below.
"""

import json
import math
import os
import struct
import sys

DEFAULT_OBJ = "/work/shared/data/cornell_box/cornell_box.obj"
DEFAULT_OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)),
                           "cornell_box.glb")
GENERATOR = "radbake scenes/make_cornell_box.py"
MM_TO_M = 0.001

# Materials, linear RGB. Order here is the order in the glTF materials array.
MATERIALS = [
    ("white", {"baseColorFactor": [0.725, 0.71, 0.68, 1.0]}),
    ("red", {"baseColorFactor": [0.63, 0.065, 0.05, 1.0]}),
    ("green", {"baseColorFactor": [0.14, 0.45, 0.091, 1.0]}),
    # Emission (17, 12, 4) = emissiveFactor (1, 12/17, 4/17) * strength 17.
    ("light", {"baseColorFactor": [0.78, 0.78, 0.78, 1.0],
               "emissiveFactor": [1.0, 12.0 / 17.0, 4.0 / 17.0],
               "emissiveStrength": 17.0}),
]

# Where each object's faces must point (unit vectors), or "outward" for the
# closed-ish blocks (face normal must point away from the block's centre).
EXPECTED_FACING = {
    "floor": (0.0, 1.0, 0.0),
    "ceiling": (0.0, -1.0, 0.0),
    "light": (0.0, -1.0, 0.0),
    "back_wall": (0.0, 0.0, -1.0),
    "green_wall": (1.0, 0.0, 0.0),   # left wall, at x = 0
    "red_wall": (-1.0, 0.0, 0.0),    # right wall, at x ~ 550
    "short_block": "outward",
    "tall_block": "outward",
}
# A wall face's unit normal must be within ~8 degrees of its expected
# direction (the red wall is slightly slanted and not quite planar).
MIN_FACING_COS = 0.99

# glTF constants
FLOAT = 5126
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
TRIANGLES = 4
GLB_MAGIC = 0x46546C67  # "glTF"
CHUNK_JSON = 0x4E4F534A  # "JSON"
CHUNK_BIN = 0x004E4942  # "BIN\0"


class ConversionError(Exception):
    pass


def fail(msg):
    print("make_cornell_box.py: error: " + msg, file=sys.stderr)
    sys.exit(1)


# ---------------------------------------------------------------- vectors

def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def length(a):
    return math.sqrt(dot(a, a))


def normalize(a):
    n = length(a)
    if n == 0.0:
        raise ConversionError("degenerate (zero-area) polygon")
    return (a[0] / n, a[1] / n, a[2] / n)


def newell_normal(pts):
    """Area-weighted normal of a polygon (length = 2 * area), CCW = front."""
    nx = ny = nz = 0.0
    for i, p in enumerate(pts):
        q = pts[(i + 1) % len(pts)]
        nx += (p[1] - q[1]) * (p[2] + q[2])
        ny += (p[2] - q[2]) * (p[0] + q[0])
        nz += (p[0] - q[0]) * (p[1] + q[1])
    return (nx, ny, nz)


def centroid(pts):
    n = float(len(pts))
    return (sum(p[0] for p in pts) / n,
            sum(p[1] for p in pts) / n,
            sum(p[2] for p in pts) / n)


def f32(x):
    """Round a double to the nearest float32 (as stored in the buffer)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


# ---------------------------------------------------------------- OBJ

def parse_obj(path):
    """Return (vertices, objects).

    vertices: list of (x, y, z) in file units (mm).
    objects: list of dicts {name, faces: [(material, [vertex indices 0-based],
             line number)]} in file order.
    """
    vertices = []
    objects = []
    current = None
    material = None
    with open(path, "r", encoding="utf-8") as fh:
        for lineno, raw in enumerate(fh, 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            tok = line.split()
            kw, args = tok[0], tok[1:]
            where = "%s:%d" % (path, lineno)
            if kw == "v":
                if len(args) < 3:
                    raise ConversionError(where + ": vertex needs 3 coordinates")
                vertices.append(tuple(float(a) for a in args[:3]))
            elif kw == "f":
                if len(args) < 3:
                    raise ConversionError(where + ": face needs >= 3 vertices")
                if current is None:
                    current = {"name": "default", "faces": []}
                    objects.append(current)
                idx = []
                for a in args:
                    i = int(a.split("/", 1)[0])
                    if i > 0:
                        i -= 1
                    elif i < 0:
                        i += len(vertices)  # relative: -1 = last vertex so far
                    else:
                        raise ConversionError(where + ": vertex index 0")
                    if not 0 <= i < len(vertices):
                        raise ConversionError(where + ": vertex index out of range")
                    idx.append(i)
                if material is None:
                    raise ConversionError(where + ": face before any usemtl")
                current["faces"].append((material, idx, lineno))
            elif kw == "o":
                current = {"name": " ".join(args), "faces": []}
                objects.append(current)
            elif kw == "usemtl":
                material = " ".join(args)
            elif kw in ("mtllib", "g", "s", "vt", "vn"):
                pass  # ignored: no .mtl file, no groups / smoothing / uvs
            else:
                raise ConversionError(where + ": unsupported OBJ keyword %r" % kw)
    return vertices, objects


# ---------------------------------------------------------------- convert

def build_meshes(vertices, objects):
    """Return a list of meshes: {name, material, positions, normals, indices}.

    Positions are in metres. Each face gets its own vertices (flat shading);
    the stored normal is the face's (Newell) unit normal.
    """
    material_names = [m[0] for m in MATERIALS]
    meshes = []
    dropped = []
    for obj in objects:
        name = obj["name"]
        if not obj["faces"]:
            print("note: object %r has no faces: no mesh" % name)
            continue
        if name not in EXPECTED_FACING:
            raise ConversionError("object %r: no expected facing known" % name)
        mats = sorted(set(f[0] for f in obj["faces"]))
        if len(mats) != 1:
            raise ConversionError("object %r uses several materials %r; one "
                                  "primitive per object is required" % (name, mats))
        mat = mats[0]
        if mat not in material_names:
            raise ConversionError("object %r: unknown material %r" % (name, mat))

        expected = EXPECTED_FACING[name]
        if expected == "outward":
            uniq = sorted(set(vertices[i] for f in obj["faces"] for i in f[1]))
            center = centroid(uniq)

        positions, normals, indices = [], [], []
        bad = []
        for _, idx, lineno in obj["faces"]:
            pts = [vertices[i] for i in idx]
            n = normalize(newell_normal(pts))
            # The floor's footprint faces of the blocks face -y (down into
            # the floor). They are the blocks' bottoms, unreachable by light:
            # drop them.
            if name == "floor" and n[1] < -MIN_FACING_COS:
                dropped.append((name, lineno, idx))
                continue
            tris = [(0, k, k + 1) for k in range(1, len(pts) - 1)]
            # Check the face normal and every fan triangle's normal.
            checks = [n]
            for a, b, c in tris:
                checks.append(normalize(cross(sub(pts[b], pts[a]),
                                              sub(pts[c], pts[a]))))
            for m in checks:
                if expected == "outward":
                    ok = dot(m, sub(centroid(pts), center)) > 0.0
                else:
                    ok = dot(m, expected) >= MIN_FACING_COS
                if not ok:
                    bad.append("line %d: normal (%.4f, %.4f, %.4f)" %
                               (lineno, m[0], m[1], m[2]))
                    break
            base = len(positions)
            for p in pts:
                positions.append((p[0] * MM_TO_M, p[1] * MM_TO_M, p[2] * MM_TO_M))
                normals.append(n)
            for a, b, c in tris:
                indices.extend((base + a, base + b, base + c))
        if bad:
            raise ConversionError(
                "object %r: faces not facing %s:\n  %s" %
                (name, "outward" if expected == "outward" else
                 "(%g, %g, %g)" % expected, "\n  ".join(bad)))
        if not indices:
            raise ConversionError("object %r: every face was dropped" % name)
        meshes.append({"name": name, "material": material_names.index(mat),
                       "positions": positions, "normals": normals,
                       "indices": indices})
    # Only drop what really is a block's bottom: the dropped face's corners
    # must be exactly the corners of one block at the face's height.
    blocks = [o for o in objects if EXPECTED_FACING.get(o["name"]) == "outward"]
    for name, lineno, idx in dropped:
        pts = set(vertices[i] for i in idx)
        y = vertices[idx[0]][1]
        if not any(pts == set(vertices[i] for f in b["faces"] for i in f[1]
                              if vertices[i][1] == y) for b in blocks):
            raise ConversionError("floor face at line %d faces -y but is not a "
                                  "block's footprint" % lineno)
        print("note: dropped %s face at line %d (f %s): faces -y, a block "
              "footprint" % (name, lineno, " ".join(str(i + 1) for i in idx)))
    return meshes


def pad4(data, byte):
    return data + byte * ((-len(data)) % 4)


def build_gltf(meshes):
    buf = bytearray()
    buffer_views, accessors, gltf_meshes, nodes = [], [], [], []

    def add_view(data, target):
        while len(buf) % 4:
            buf.append(0)
        buffer_views.append({"buffer": 0, "byteOffset": len(buf),
                             "byteLength": len(data), "target": target})
        buf.extend(data)
        return len(buffer_views) - 1

    for m in meshes:
        pos32 = [tuple(f32(c) for c in p) for p in m["positions"]]
        pos_data = b"".join(struct.pack("<3f", *p) for p in pos32)
        nrm_data = b"".join(struct.pack("<3f", *n) for n in m["normals"])
        nverts = len(pos32)
        if nverts <= 65535:
            ctype, fmt = UNSIGNED_SHORT, "<%dH"
        else:
            ctype, fmt = UNSIGNED_INT, "<%dI"
        idx_data = struct.pack(fmt % len(m["indices"]), *m["indices"])

        pv = add_view(pos_data, ARRAY_BUFFER)
        accessors.append({
            "bufferView": pv, "byteOffset": 0, "componentType": FLOAT,
            "count": nverts, "type": "VEC3",
            "min": [min(p[k] for p in pos32) for k in range(3)],
            "max": [max(p[k] for p in pos32) for k in range(3)],
        })
        pos_acc = len(accessors) - 1
        nv = add_view(nrm_data, ARRAY_BUFFER)
        accessors.append({"bufferView": nv, "byteOffset": 0,
                          "componentType": FLOAT, "count": nverts,
                          "type": "VEC3"})
        nrm_acc = len(accessors) - 1
        iv = add_view(idx_data, ELEMENT_ARRAY_BUFFER)
        accessors.append({"bufferView": iv, "byteOffset": 0,
                          "componentType": ctype, "count": len(m["indices"]),
                          "type": "SCALAR"})
        idx_acc = len(accessors) - 1

        gltf_meshes.append({"name": m["name"], "primitives": [{
            "attributes": {"POSITION": pos_acc, "NORMAL": nrm_acc},
            "indices": idx_acc, "material": m["material"], "mode": TRIANGLES}]})
        nodes.append({"name": m["name"], "mesh": len(gltf_meshes) - 1})

    while len(buf) % 4:
        buf.append(0)

    materials = []
    for name, p in MATERIALS:
        mat = {"name": name,
               "pbrMetallicRoughness": {"baseColorFactor": p["baseColorFactor"],
                                        "metallicFactor": 0.0,
                                        "roughnessFactor": 1.0},
               "doubleSided": False}
        if "emissiveFactor" in p:
            mat["emissiveFactor"] = p["emissiveFactor"]
            mat["extensions"] = {"KHR_materials_emissive_strength": {
                "emissiveStrength": p["emissiveStrength"]}}
        materials.append(mat)

    gltf = {
        "asset": {"version": "2.0", "generator": GENERATOR},
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "scene": 0,
        "scenes": [{"name": "cornell_box", "nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": gltf_meshes,
        "materials": materials,
        "accessors": accessors,
        "bufferViews": buffer_views,
        "buffers": [{"byteLength": len(buf)}],
    }
    return gltf, bytes(buf)


def write_glb(path, gltf, bin_data):
    js = json.dumps(gltf, separators=(",", ":"), ensure_ascii=True,
                    allow_nan=False).encode("ascii")
    js = pad4(js, b" ")
    bin_data = pad4(bin_data, b"\0")
    total = 12 + 8 + len(js) + 8 + len(bin_data)
    out = b"".join([
        struct.pack("<III", GLB_MAGIC, 2, total),
        struct.pack("<II", len(js), CHUNK_JSON), js,
        struct.pack("<II", len(bin_data), CHUNK_BIN), bin_data,
    ])
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(out)
    os.replace(tmp, path)
    return len(out)


# ---------------------------------------------------------------- verify

def verify_glb(path):
    """Re-read a GLB independently of the writer and check it.

    Raises ConversionError on any problem; prints a summary.
    """
    def check(cond, msg):
        if not cond:
            raise ConversionError("verify %s: %s" % (path, msg))

    with open(path, "rb") as fh:
        data = fh.read()
    check(len(data) >= 12, "file too short")
    magic, version, total = struct.unpack_from("<III", data, 0)
    check(magic == GLB_MAGIC, "bad magic")
    check(version == 2, "GLB version %d" % version)
    check(total == len(data), "header length %d != file size %d" % (total, len(data)))
    check(total % 4 == 0, "file length not a multiple of 4")

    jlen, jtype = struct.unpack_from("<II", data, 12)
    check(jtype == CHUNK_JSON, "first chunk is not JSON")
    check(jlen % 4 == 0, "JSON chunk length not 4-aligned")
    jbytes = data[20:20 + jlen]
    body = jbytes.rstrip(b" ")
    check(body.endswith(b"}") and jlen - len(body) < 4,
          "JSON chunk must be padded with at most 3 spaces")
    gltf = json.loads(jbytes.decode("utf-8"))

    off = 20 + jlen
    blen, btype = struct.unpack_from("<II", data, off)
    check(btype == CHUNK_BIN, "second chunk is not BIN")
    check(blen % 4 == 0, "BIN chunk length not 4-aligned")
    check(off + 8 + blen == total, "trailing bytes after BIN chunk")
    bin_data = data[off + 8:off + 8 + blen]

    check(gltf["asset"]["version"] == "2.0", "asset.version")
    check(gltf["asset"].get("generator") == GENERATOR, "asset.generator")
    check(len(gltf["buffers"]) == 1 and "uri" not in gltf["buffers"][0],
          "expected one buffer without uri")
    blength = gltf["buffers"][0]["byteLength"]
    check(blength <= blen and blen - blength < 4, "buffer byteLength vs BIN chunk")
    check(all(b == 0 for b in bin_data[blength:]), "BIN padding not zero")
    for ext in gltf.get("extensionsUsed", []):
        check(ext == "KHR_materials_emissive_strength", "unexpected extension " + ext)

    sizes = {FLOAT: (4, "f"), UNSIGNED_SHORT: (2, "H"), UNSIGNED_INT: (4, "I"),
             5121: (1, "B")}
    ncomp = {"SCALAR": 1, "VEC3": 3}

    def read_accessor(i):
        acc = gltf["accessors"][i]
        bv = gltf["bufferViews"][acc["bufferView"]]
        check(bv["buffer"] == 0, "bufferView buffer index")
        size, fmt = sizes[acc["componentType"]]
        n = ncomp[acc["type"]]
        start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
        check(start % 4 == 0 and bv.get("byteOffset", 0) % 4 == 0,
              "accessor %d offset not 4-aligned" % i)
        check("byteStride" not in bv, "unexpected byteStride")
        nbytes = acc["count"] * n * size
        check(acc.get("byteOffset", 0) + nbytes <= bv["byteLength"],
              "accessor %d overruns its bufferView" % i)
        check(bv.get("byteOffset", 0) + bv["byteLength"] <= blength,
              "bufferView overruns the buffer")
        vals = struct.unpack_from("<%d%s" % (acc["count"] * n, fmt), bin_data, start)
        if n == 1:
            return acc, list(vals)
        return acc, [tuple(vals[k:k + n]) for k in range(0, len(vals), n)]

    mat_area = {}
    total_tris = 0
    print("%-12s %5s %6s  %-6s %10s" % ("node", "tris", "verts", "mat", "area m^2"))
    for node in gltf["nodes"]:
        mesh = gltf["meshes"][node["mesh"]]
        check(len(mesh["primitives"]) == 1, "one primitive per mesh")
        prim = mesh["primitives"][0]
        check(prim.get("mode", 4) == TRIANGLES, "mode must be triangles")
        pacc, pos = read_accessor(prim["attributes"]["POSITION"])
        nacc, nrm = read_accessor(prim["attributes"]["NORMAL"])
        iacc, idx = read_accessor(prim["indices"])
        check(pacc["componentType"] == FLOAT and pacc["type"] == "VEC3", "POSITION type")
        check(nacc["componentType"] == FLOAT and nacc["type"] == "VEC3", "NORMAL type")
        check(iacc["componentType"] in (UNSIGNED_SHORT, UNSIGNED_INT), "index type")
        check(len(nrm) == len(pos), "NORMAL count != POSITION count")
        check(len(idx) % 3 == 0, "index count not a multiple of 3")
        check(all(0 <= i < len(pos) for i in idx), "index out of range")
        check(pacc["min"] == [min(p[k] for p in pos) for k in range(3)] and
              pacc["max"] == [max(p[k] for p in pos) for k in range(3)],
              "POSITION min/max of node %r" % node["name"])
        for n in nrm:
            check(abs(length(n) - 1.0) < 1e-5, "NORMAL not unit length")
        area = 0.0
        for t in range(0, len(idx), 3):
            a, b, c = (pos[idx[t]], pos[idx[t + 1]], pos[idx[t + 2]])
            g = cross(sub(b, a), sub(c, a))  # CCW front-face normal * 2 area
            check(length(g) > 0.0, "degenerate triangle in %r" % node["name"])
            gn = normalize(g)
            for k in idx[t:t + 3]:
                check(dot(gn, nrm[k]) > MIN_FACING_COS,
                      "winding disagrees with NORMAL in %r" % node["name"])
            area += 0.5 * length(g)
        mname = gltf["materials"][prim["material"]]["name"]
        mat_area[mname] = mat_area.get(mname, 0.0) + area
        ntris = len(idx) // 3
        total_tris += ntris
        print("%-12s %5d %6d  %-6s %10.6f" % (node["name"], ntris, len(pos), mname, area))
    print("total triangles: %d" % total_tris)
    print("area per material (m^2):")
    for m in gltf["materials"]:
        print("  %-6s %.6f" % (m["name"], mat_area.get(m["name"], 0.0)))
    return total_tris, mat_area


# ---------------------------------------------------------------- main

def main(argv):
    try:
        if len(argv) > 1 and argv[1] == "--check":
            verify_glb(argv[2] if len(argv) > 2 else DEFAULT_OUT)
            return 0
        if len(argv) > 3:
            fail("usage: make_cornell_box.py [OBJ] [OUT.glb] | --check [FILE.glb]")
        obj_path = argv[1] if len(argv) > 1 else DEFAULT_OBJ
        out_path = argv[2] if len(argv) > 2 else DEFAULT_OUT
        vertices, objects = parse_obj(obj_path)
        meshes = build_meshes(vertices, objects)
        gltf, bin_data = build_gltf(meshes)
        size = write_glb(out_path, gltf, bin_data)
        print("wrote %s (%d bytes)" % (out_path, size))
        verify_glb(out_path)
    except (ConversionError, OSError, ValueError, KeyError) as e:
        fail(str(e))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
