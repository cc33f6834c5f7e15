# Issue 15's room: six 20 cm slabs closing a 4 x 4 x 3 m room with no opening, a box floating
# inside, a 4 W/m^2 sun outside, exported by Blender's glTF exporter with its defaults (materials
# doubleSided unless backface culling is on; --single turns backface culling on).
#   blender -b --python tests/bench/two_sided_room.py -- OUT.glb [--single] [--window] [--lamp]
# --window cuts a 1 x 1 m window into the wall at x = 0; --lamp adds a 20 W point lamp inside.
# (Blender 3.4's importer/exporter imports numpy.bool, gone from numpy 1.24: aliased below.)
import numpy; numpy.bool = bool
import bpy, sys, math
bpy.ops.wm.read_factory_settings(use_empty=True)
mat = bpy.data.materials.new("white"); mat.use_nodes = True
mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1)
single = "--single" in sys.argv
mat.use_backface_culling = single
def slab(name, lo, hi):
    c = [(a + b) / 2 for a, b in zip(lo, hi)]; s = [(b - a) / 2 for a, b in zip(lo, hi)]
    bpy.ops.mesh.primitive_cube_add(location=c)
    o = bpy.context.object; o.name = name; o.scale = s
    bpy.ops.object.transform_apply(scale=True)
    o.data.materials.append(mat)
t = 0.2
# Blender is z-up: the room is 4 x 4 x 3 (z up)
slab("floor", (-t, -t, -t), (4 + t, 4 + t, 0))
slab("roof", (-t, -t, 3), (4 + t, 4 + t, 3 + t))
if "--window" in sys.argv:  # the wall at x = 0 in four pieces around a window y in [1.5, 2.5], z in [1, 2]
    slab("wall_x0_low", (-t, -t, 0), (0, 4 + t, 1))
    slab("wall_x0_high", (-t, -t, 2), (0, 4 + t, 3))
    slab("wall_x0_left", (-t, -t, 1), (0, 1.5, 2))
    slab("wall_x0_right", (-t, 2.5, 1), (0, 4 + t, 2))
else:
    slab("wall_x0", (-t, -t, 0), (0, 4 + t, 3))
slab("wall_x4", (4, -t, 0), (4 + t, 4 + t, 3))
slab("wall_y0", (0, -t, 0), (4, 0, 3))
slab("wall_y4", (0, 4, 0), (4, 4 + t, 3))
slab("box", (1.5, 1.5, 0.5), (2.5, 2.5, 1.5))
sun = bpy.data.lights.new("sun", "SUN"); sun.energy = 4
o = bpy.data.objects.new("sun", sun); bpy.context.scene.collection.objects.link(o)
o.rotation_euler = (math.radians(30), math.radians(20), 0)
if "--lamp" in sys.argv:
    lamp = bpy.data.lights.new("lamp", "POINT"); lamp.energy = 20
    o = bpy.data.objects.new("lamp", lamp); bpy.context.scene.collection.objects.link(o)
    o.location = (3, 3, 2.5)
out = sys.argv[sys.argv.index("--") + 1]
bpy.ops.export_scene.gltf(filepath=out, export_format="GLB", export_lights=True)
