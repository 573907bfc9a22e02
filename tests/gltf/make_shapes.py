"""Makes the skinned and shape-keyed glTF test files with Blender's own exporter, and Blender's own
evaluated meshes at some frames to compare them with (the `bpy` package, Blender as a Python
module): `pip install bpy`, then `python3 tests/gltf/make_shapes.py` from the project root.

- bend.glb: a cylinder (triangles only) skinned to a chain of three bones of an armature that is
  itself moved and turned, the bones' rotations keyed over frames 1..24 at 24 fps; a camera.
- shapes.glb: a grid with two shape keys ("Bump", "Wave") whose values are keyed over frames
  1..24, on an object moved and turned; a camera. Its morph targets are plain accessors
  (`export_try_sparse_sk` off); shapes_sparse.glb is the same scene with Blender's default sparse
  accessors.
- bend_FFFF.obj, shapes_FFFF.obj at Blender frames F in FRAMES: Blender's evaluated mesh (the
  depsgraph's, armature and shape keys applied) in world space, in glTF's axes (+Y up: glTF
  (x, y, z) is Blender's (x, z, −y)), each coordinate written with 17 significant digits (the
  f32 vertex times the f32 world matrix, in f64), triangles as Blender's loop triangles.

Blender's exporter writes frame F at glTF time F/24 s (not from the scene's first frame): quatrace
frame F at the default 24 fps.
"""
import math
import os
import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
FRAMES = [1, 7, 13, 24]


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 24
    scene.frame_start, scene.frame_end = 1, 24
    bpy.context.preferences.edit.keyframe_new_interpolation_type = "LINEAR"
    return scene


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
    scene.render.resolution_x, scene.render.resolution_y = 160, 120


def mesh_object(scene, name, vertices, triangles):
    data = bpy.data.meshes.new(name)
    data.from_pydata(vertices, [], triangles)
    data.update()
    data.shade_smooth()
    obj = bpy.data.objects.new(name, data)
    scene.collection.objects.link(obj)
    return obj


def export(name, sparse):
    bpy.ops.export_scene.gltf(
        filepath=os.path.join(HERE, name + ".glb"),
        export_format="GLB",
        export_cameras=True,
        export_animations=True,
        export_yup=True,
        export_apply=False,
        export_try_sparse_sk=sparse,
    )


def write_evaluated(scene, obj, name):
    """Blender's evaluated `obj` at each of FRAMES, as OBJs in world space and glTF's axes."""
    for frame in FRAMES:
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        mesh.calc_loop_triangles()
        m = [[float(evaluated.matrix_world[r][c]) for c in range(4)] for r in range(4)]
        lines = [f"# Blender {bpy.app.version_string}: '{obj.name}' evaluated at frame {frame}"]
        for v in mesh.vertices:
            p = [float(c) for c in v.co] + [1.0]
            x, y, z = (sum(m[r][c] * p[c] for c in range(4)) for r in range(3))
            lines.append("v " + " ".join(f"{c:.17g}" for c in (x, z, -y)))
        for t in mesh.loop_triangles:
            lines.append("f " + " ".join(str(i + 1) for i in t.vertices))
        evaluated.to_mesh_clear()
        with open(os.path.join(HERE, f"{name}_{frame:04}.obj"), "w") as f:
            f.write("\n".join(lines) + "\n")
    scene.frame_set(1)


def cylinder(around=16, rings=13, radius=0.3, height=3.0):
    """An open cylinder along +Z from 0 to `height`, capped by fans, in triangles."""
    vertices = []
    for r in range(rings):
        z = height * r / (rings - 1)
        for k in range(around):
            a = 2.0 * math.pi * k / around
            vertices.append((radius * math.cos(a), radius * math.sin(a), z))
    triangles = []
    for r in range(rings - 1):
        for k in range(around):
            a, b = r * around + k, r * around + (k + 1) % around
            triangles += [(a, b, b + around), (a, b + around, a + around)]
    bottom, top = len(vertices), len(vertices) + 1
    vertices += [(0.0, 0.0, 0.0), (0.0, 0.0, height)]
    last = (rings - 1) * around
    for k in range(around):
        triangles.append((bottom, (k + 1) % around, k))
        triangles.append((top, last + k, last + (k + 1) % around))
    return vertices, triangles


def bend():
    scene = reset()
    vertices, triangles = cylinder()
    body = mesh_object(scene, "Tube", vertices, triangles)
    data = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", data)
    scene.collection.objects.link(rig)
    rig.location = (0.2, 0.1, -0.3)
    rig.rotation_euler = (0.0, 0.0, math.radians(20.0))
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    names, parent = [], None
    for i in range(3):
        bone = data.edit_bones.new(f"Bone{i}")
        bone.head, bone.tail = (0.0, 0.0, float(i)), (0.0, 0.0, float(i + 1))
        bone.parent = parent
        bone.use_connect = parent is not None
        names.append(bone.name)
        parent = bone
    bpy.ops.object.mode_set(mode="OBJECT")
    # Each vertex on two bones at most, the weights a hat of the height summing to 1.
    groups = [body.vertex_groups.new(name=n) for n in names]
    for index, (_, _, z) in enumerate(vertices):
        centre = min(max(z - 0.5, 0.0), 2.0)
        lower = min(int(centre), 1)
        upper_weight = centre - lower
        for group, weight in ((lower, 1.0 - upper_weight), (lower + 1, upper_weight)):
            if weight > 0.0:
                groups[group].add([index], weight, "REPLACE")
    body.parent = rig
    body.modifiers.new("Armature", "ARMATURE").object = rig
    keys = {1: (0.0, 0.0, 0.0), 12: (35.0, 40.0, -30.0), 24: (-20.0, 60.0, 45.0)}
    for frame, angles in keys.items():
        for bone, angle in zip(rig.pose.bones, angles):
            bone.rotation_mode = "QUATERNION"
            axis = (1.0, 0.0, 0.0) if bone.name != "Bone1" else (0.6, 0.0, 0.8)
            half = math.radians(angle) / 2.0
            bone.rotation_quaternion = (math.cos(half), *(math.sin(half) * a for a in axis))
            bone.keyframe_insert("rotation_quaternion", frame=frame)
    camera(scene, (7.0, -1.0, 1.8), (90.0, 0.0, 82.0))
    export("bend", sparse=False)
    write_evaluated(scene, body, "bend")


def grid(cells=10, size=2.0):
    """A square of `cells` × `cells` quads in the XY plane, in triangles."""
    n = cells + 1
    vertices = [
        (size * (i / cells - 0.5), size * (j / cells - 0.5), 0.0) for j in range(n) for i in range(n)
    ]
    triangles = []
    for j in range(cells):
        for i in range(cells):
            a = j * n + i
            triangles += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    return vertices, triangles


def shapes(sparse):
    scene = reset()
    vertices, triangles = grid()
    sheet = mesh_object(scene, "Sheet", vertices, triangles)
    sheet.location = (0.1, 0.2, 0.0)
    sheet.rotation_euler = (math.radians(10.0), 0.0, math.radians(15.0))
    sheet.shape_key_add(name="Basis")
    bump = sheet.shape_key_add(name="Bump")
    wave = sheet.shape_key_add(name="Wave")
    for (x, y, z), b, w in zip(vertices, bump.data, wave.data):
        # Only the middle bulges, so that Blender writes its displacements sparse when it may.
        r2 = x * x + y * y
        b.co = (x, y, z + (0.8 * math.exp(-4.0 * r2) if r2 < 0.3 else 0.0))
        w.co = (x + 0.1 * math.sin(3.0 * y), y, z + 0.3 * math.sin(3.0 * x))
    values = {1: (0.0, 0.2), 12: (1.0, 0.5), 24: (0.3, 1.0)}
    for frame, (b, w) in values.items():
        bump.value, wave.value = b, w
        bump.keyframe_insert("value", frame=frame)
        wave.keyframe_insert("value", frame=frame)
    camera(scene, (0.0, -4.0, 3.0), (55.0, 0.0, 0.0))
    export("shapes_sparse" if sparse else "shapes", sparse=sparse)
    if not sparse:
        write_evaluated(scene, sheet, "shapes")


bend()
shapes(sparse=False)
shapes(sparse=True)
