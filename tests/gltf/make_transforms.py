"""Makes the glTF test file of tests/gltf_transforms.rs with Blender's own glTF exporter (the
`bpy` package, Blender 5 as a Python module): `pip install bpy==5.0.1`, then
`python3.11 tests/gltf/make_transforms.py` from the project root.

- stretched.glb: an empty scaled (1, 2, 0.5) parenting a cube rotated about all three axes (its
  world transform has a shear, which glTF's nodes express as the parent's scale and the child's
  rotation), and a camera looking at it.
"""
import math
import os
import bpy

HERE = os.path.dirname(os.path.abspath(__file__))


def stretched():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    parent = bpy.data.objects.new("Stretch", None)
    scene.collection.objects.link(parent)
    parent.location = (0.2, -0.1, 0.0)
    parent.scale = (1.0, 2.0, 0.5)
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    cube = bpy.context.active_object
    cube.name = "Turned"
    cube.location = (0.3, 0.0, 0.4)
    cube.rotation_euler = [math.radians(a) for a in (30.0, 20.0, 50.0)]
    cube.parent = parent
    data = bpy.data.cameras.new("Camera")
    data.lens_unit = "FOV"
    data.sensor_fit = "VERTICAL"
    data.angle = math.radians(40.0)
    camera = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(camera)
    camera.location = (4.0, -5.0, 3.0)
    camera.rotation_euler = [math.radians(a) for a in (65.0, 0.0, 38.0)]
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y = 320, 240
    bpy.ops.export_scene.gltf(
        filepath=os.path.join(HERE, "stretched.glb"),
        export_format="GLB",
        export_cameras=True,
        export_yup=True,
        export_apply=False,
    )


stretched()
