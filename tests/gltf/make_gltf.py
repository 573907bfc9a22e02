"""Makes the glTF test files with Blender's own glTF exporter (the `bpy` package, Blender as a
Python module): `pip install bpy`, then `python3 tests/gltf/make_gltf.py` from the project root.

- hierarchy.gltf / hierarchy.glb: an empty rotated about two axes, parenting a rotated, uniformly
  scaled cube and a torus; a camera; a red material; the torus animated (location and rotation
  keys, LINEAR) over frames 1..24 at 24 fps.
- single.gltf + single.obj: one bumpy mesh at the identity, and a camera, to compare with the same
  mesh placed by a TOML scene.
- textured.gltf + texture.png, textured.obj + textured.mtl: a plane facing the camera with a
  4 × 4 block (64 × 64 pixel) base colour texture (repeating), to compare with the same plane as OBJ + MTL; and
  textured_jpeg.glb, the same with the image as an embedded JPEG.
- wrap.glb: two planes whose UVs run from 0 to 2, one texture mirrored (MIRROR: MIRRORED_REPEAT),
  the other clamped (EXTEND: CLAMP_TO_EDGE).
"""
import math
import os
import bpy

HERE = os.path.dirname(os.path.abspath(__file__))


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 24
    scene.frame_start, scene.frame_end = 1, 24
    return scene


def material(name, color):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    m.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (*color, 1.0)
    return m


def camera(scene, location, rotation_deg):
    data = bpy.data.cameras.new("Camera")
    data.lens_unit = "FOV"
    data.sensor_fit = "VERTICAL"
    data.angle = math.radians(40.0)
    obj = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(obj)
    obj.location = location
    obj.rotation_euler = [math.radians(a) for a in rotation_deg]
    scene.camera = obj
    scene.render.resolution_x, scene.render.resolution_y = 320, 240


def export(name, fmt):
    ext = {"GLTF_SEPARATE": ".gltf", "GLB": ".glb"}[fmt]
    bpy.ops.export_scene.gltf(
        filepath=os.path.join(HERE, name + ext),
        export_format=fmt,
        export_cameras=True,
        export_animations=True,
        export_yup=True,
        export_apply=False,
    )


def hierarchy():
    scene = reset()
    red = material("Red", (0.8, 0.1, 0.1))
    parent = bpy.data.objects.new("Pivot", None)
    scene.collection.objects.link(parent)
    parent.location = (0.5, 0.0, 0.25)
    parent.rotation_euler = (math.radians(20.0), 0.0, math.radians(35.0))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(1.0, 0.0, 0.0))
    cube = bpy.context.active_object
    cube.name = "Cube"
    cube.rotation_euler = (0.0, math.radians(30.0), 0.0)
    cube.scale = (0.8, 0.8, 0.8)
    cube.data.materials.append(red)
    cube.parent = parent
    bpy.ops.mesh.primitive_torus_add(major_radius=0.6, minor_radius=0.2, location=(-1.2, 0.0, 0.0))
    torus = bpy.context.active_object
    torus.name = "Torus"
    torus.parent = parent
    bpy.context.preferences.edit.keyframe_new_interpolation_type = "LINEAR"
    torus.keyframe_insert("location", frame=1)
    torus.keyframe_insert("rotation_euler", frame=1)
    torus.location = (-1.2, 0.8, 0.3)
    torus.rotation_euler = (math.radians(90.0), 0.0, math.radians(45.0))
    torus.keyframe_insert("location", frame=24)
    torus.keyframe_insert("rotation_euler", frame=24)
    camera(scene, (0.0, -6.0, 2.0), (75.0, 0.0, 0.0))
    export("hierarchy", "GLTF_SEPARATE")
    export("hierarchy", "GLB")


def single():
    scene = reset()
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12, radius=1.0)
    sphere = bpy.context.active_object
    sphere.name = "Ball"
    for v in sphere.data.vertices:
        v.co *= 1.0 + 0.1 * math.sin(5.0 * v.co.z)
    camera(scene, (0.4, -4.0, 1.0), (78.0, 0.0, 5.0))
    export("single", "GLTF_SEPARATE")
    bpy.ops.object.select_all(action="DESELECT")
    sphere.select_set(True)
    bpy.ops.wm.obj_export(
        filepath=os.path.join(HERE, "single.obj"),
        export_selected_objects=True,
        export_materials=False,
        export_uv=False,
        export_normals=False,
        forward_axis="NEGATIVE_Z",
        up_axis="Y",
        export_triangulated_mesh=True,
    )


# The 4 × 4 texels, top row first: distinct colours, so that any flip or transpose shows.
TEXELS = [
    [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 0.0)],
    [(0.0, 1.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.0), (0.5, 0.5, 0.5)],
    [(0.25, 0.0, 0.0), (0.0, 0.25, 0.0), (0.0, 0.0, 0.25), (0.25, 0.25, 0.0)],
    [(0.0, 0.25, 0.25), (0.25, 0.0, 0.25), (0.75, 0.75, 0.75), (0.1, 0.1, 0.1)],
]


# Each texel a block of BLOCK × BLOCK pixels (JPEG's 16 × 16 colour blocks, so that the JPEG
# copy keeps the colours).
BLOCK = 16


def texture_image():
    size = 4 * BLOCK
    image = bpy.data.images.new("texture", width=size, height=size)
    pixels = []
    for row in reversed(TEXELS):  # Blender's pixels start at the bottom row.
        line = []
        for r, g, b in row:
            line += [r, g, b, 1.0] * BLOCK
        pixels += line * BLOCK
    image.pixels = pixels
    image.filepath_raw = os.path.join(HERE, "texture.png")
    image.file_format = "PNG"
    image.save()
    return image


def textured_material(name, image, extension):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    nodes = m.node_tree.nodes
    node = nodes.new("ShaderNodeTexImage")
    node.image = image
    node.extension = extension
    bsdf = nodes["Principled BSDF"]
    m.node_tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Specular IOR Level"].default_value = 0.0  # no MTL highlight (glTF has none)
    return m


def plane(name, location, material, uv_scale):
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=location, rotation=(math.radians(90.0), 0.0, 0.0))
    obj = bpy.context.active_object
    obj.name = name
    obj.data.materials.append(material)
    for loop in obj.data.uv_layers.active.data:
        loop.uv = (loop.uv[0] * uv_scale, loop.uv[1] * uv_scale)
    return obj


def textured():
    scene = reset()
    image = texture_image()
    board = plane("Board", (0.0, 0.0, 0.0), textured_material("Texels", image, "REPEAT"), 1.0)
    camera(scene, (0.0, -4.0, 0.0), (90.0, 0.0, 0.0))
    export("textured", "GLTF_SEPARATE")
    bpy.ops.export_scene.gltf(
        filepath=os.path.join(HERE, "textured_jpeg.glb"),
        export_format="GLB",
        export_cameras=True,
        export_image_format="JPEG",
        export_jpeg_quality=95,
    )
    bpy.ops.object.select_all(action="DESELECT")
    board.select_set(True)
    bpy.ops.wm.obj_export(
        filepath=os.path.join(HERE, "textured.obj"),
        export_selected_objects=True,
        export_materials=True,
        export_uv=True,
        export_normals=False,
        path_mode="STRIP",
        forward_axis="NEGATIVE_Z",
        up_axis="Y",
        export_triangulated_mesh=True,
    )


def wrap():
    scene = reset()
    image = texture_image()
    plane("Mirrored", (-1.1, 0.0, 0.0), textured_material("Mirror", image, "MIRROR"), 2.0)
    plane("Clamped", (1.1, 0.0, 0.0), textured_material("Clamp", image, "EXTEND"), 2.0)
    camera(scene, (0.0, -6.0, 0.0), (90.0, 0.0, 0.0))
    export("wrap", "GLB")


hierarchy()
single()
textured()
wrap()
