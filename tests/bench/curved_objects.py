# docs/accuracy.md's faceted curved objects: Blender's default cube, a UV sphere and a cylinder
# standing on a 10 m plane, all grey 0.8, lit by Blender's default 1000 W point light, exported by
# Blender's glTF exporter with its lights.
#   blender -b --python tests/bench/curved_objects.py -- OUT.glb [--single]
# Materials are double-sided, Blender's default, unless --single (backface culling on).
# (Blender 3.4's importer/exporter imports numpy.bool, gone from numpy 1.24: aliased below.)
import numpy; numpy.bool = bool
import bpy, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
mat = bpy.data.materials.new("grey"); mat.use_nodes = True
mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1)
mat.use_backface_culling = "--single" in sys.argv
def add(op, **kw):
    op(**kw)
    o = bpy.context.object
    o.data.materials.append(mat)
add(bpy.ops.mesh.primitive_plane_add, size=10, location=(0, 0, 0))
add(bpy.ops.mesh.primitive_cube_add, size=2, location=(0, 0, 1))              # the default cube
add(bpy.ops.mesh.primitive_uv_sphere_add, radius=1, location=(3, 0, 1))      # 32 segments, 16 rings
add(bpy.ops.mesh.primitive_cylinder_add, radius=1, depth=2, location=(-3, 0, 1))  # 32 sides
lamp = bpy.data.lights.new("lamp", "POINT"); lamp.energy = 1000              # the default light
o = bpy.data.objects.new("lamp", lamp); bpy.context.scene.collection.objects.link(o)
o.location = (4.08, 1.01, 5.9)                                               # where the default scene has it
out = sys.argv[sys.argv.index("--") + 1]
bpy.ops.export_scene.gltf(filepath=out, export_format="GLB", export_lights=True)
