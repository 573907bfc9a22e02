"""The Python package against the command line: the same arrays, cameras, errors and figures.

Run by `cargo test --release` (tests/python.rs), which builds the package into a virtual
environment and sets QUATRACE_BIN to the command line it is compared with.
"""

import _thread
import os
import subprocess
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import quatrace

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
BAD_INPUTS = ROOT / "tests" / "bad_inputs"
CLI = os.environ.get("QUATRACE_BIN", str(ROOT / "target" / "release" / "quatrace"))
SMALL = ["--width", "160", "--height", "90"]
EVERY_CHANNEL = ["R", "G", "B", "A", "Z", "N", "id", "distance"]


def cli(*args, cwd):
    subprocess.run([CLI, *map(str, args), "-q"], cwd=cwd, check=True)


def small(scene):
    return scene.with_camera(width=160, height=90)


def assert_same_bytes(ours, theirs):
    assert sorted(ours) == sorted(theirs)
    for name, array in ours.items():
        assert array.dtype == theirs[name].dtype, name
        assert array.shape == theirs[name].shape, name
        assert array.tobytes() == theirs[name].tobytes(), name


@pytest.mark.parametrize("name", ["orbit.toml", "materials.toml", "inversion.toml", "mirrors.toml"])
def test_render_and_raster_arrays_are_the_cli_exr_channels_bit_for_bit(name, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = small(quatrace.Scene.load(SCENES / name))
    channels = ",".join(EVERY_CHANNEL)
    for command in ["render", "raster"]:
        exr = tmp_path / f"{command}.exr"
        cli(command, SCENES / name, "-o", exr, "--channels", channels, "--frame", 3, *SMALL, cwd=tmp_path)
        make = getattr(scene, command)
        ours = make(channels=EVERY_CHANNEL, frame=3)
        assert_same_bytes(ours, quatrace.read_exr(exr))


def test_samples_per_pixel_and_default_channels_match_the_cli(tmp_path):
    scene = small(quatrace.Scene.load(SCENES / "materials.toml"))
    exr = tmp_path / "lit.exr"
    cli("render", SCENES / "materials.toml", "-o", exr, "--spp", 2, *SMALL, cwd=tmp_path)
    ours = scene.render(spp=2)
    assert sorted(ours) == ["A", "B", "G", "N", "R", "Z", "id.instance", "id.primitive"]
    assert_same_bytes(ours, quatrace.read_exr(exr))


def test_with_camera_is_the_toml_scene_with_that_camera():
    cube = '[[mesh]]\nname = "c"\nbuiltin = "cube"\n[[instance]]\nmesh = "c"\nangle_deg = 30\naxis = [0, 1, 0]\n'
    camera = '[camera]\nposition = [1.5, 2.0, 4.0]\nlook_at = [0.0, 0.0, 0.0]\nfov_y_deg = 35.0\n'
    image = "[image]\nwidth = 120\nheight = 80\n"
    direct = quatrace.Scene.from_toml(camera + image + cube)
    moved = quatrace.Scene.from_toml(image + cube).with_camera(
        position=[1.5, 2.0, 4.0], look_at=[0.0, 0.0, 0.0], fov_y_deg=35.0
    )
    assert moved.position == direct.position
    assert moved.rotation == direct.rotation
    assert moved.fov_y_deg == direct.fov_y_deg
    assert_same_bytes(moved.render(channels=["Z", "A"]), direct.render(channels=["Z", "A"]))
    with pytest.raises(quatrace.SceneError) as bad:
        direct.with_camera(rotation=[0.0, 0.0, 0.0, 0.0])
    assert bad.value.location == "camera.rotation"
    with pytest.raises(quatrace.SceneError) as bad:
        direct.with_camera(fov_y_deg=float("nan"))
    assert bad.value.location == "camera.fov_y_deg"


def test_unprojecting_z_lands_on_the_hit_triangles(tmp_path):
    # Two triangles at different depths and slants, as an OBJ.
    obj = tmp_path / "two.obj"
    obj.write_text(
        "v -2 -1 -6\nv 1 -1 -4\nv -1 2 -5\n"
        "v 0 -2 -9\nv 3 -1 -8\nv 1 3 -10\n"
        "f 1 2 3\nf 4 5 6\n"
    )
    scene = quatrace.Scene.from_toml(
        '[camera]\nposition = [0.3, 0.2, 1.0]\nlook_at = [0.2, 0.1, -7.0]\nup = [0.1, 1.0, 0.0]\n'
        '[image]\nwidth = 200\nheight = 150\n[[mesh]]\nname = "two"\npath = "two.obj"\n'
        '[[instance]]\nmesh = "two"\n',
        base_dir=str(tmp_path),
    )
    vertices = np.array([[float(x) for x in line.split()[1:]] for line in obj.read_text().splitlines() if line.startswith("v ")])
    triangles = [vertices[0:3], vertices[3:6]]
    arrays = scene.render(channels=["Z", "id"])
    _, world_to_ndc = scene.camera_matrices()
    ndc_to_world = np.linalg.inv(world_to_ndc)
    z, primitive = arrays["Z"], arrays["id.primitive"]
    js, is_ = np.nonzero(np.isfinite(z))
    assert len(js) > 1000 and set(np.unique(primitive[js, is_])) == {0, 1}
    for j, i in zip(js, is_):
        d = float(z[j, i])
        p = ndc_to_world @ np.array([(i + 0.5) / 200, (j + 0.5) / 150, 1.0 / d, 1.0])
        point = p[:3] / p[3]
        a, b, c = triangles[primitive[j, i]]
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal)
        # On the triangle's plane (within the f32 depth's rounding) and inside it.
        assert abs(np.dot(point - a, normal)) <= 1e-5 * d
        for u, v, w in [(a, b, c), (b, c, a), (c, a, b)]:
            assert np.dot(np.cross(v - u, point - u), normal) >= -1e-5 * d


def test_camera_matrices_are_the_exr_header_s(tmp_path):
    scene = quatrace.Scene.load(SCENES / "orbit.toml")
    exr = tmp_path / "z.exr"
    cli("render", SCENES / "orbit.toml", "-o", exr, "--channels", "Z", cwd=tmp_path)
    header = subprocess.run(["exrheader", str(exr)], capture_output=True, text=True).stdout
    world_to_camera, _ = scene.camera_matrices()
    # exrheader prints the row-vector (Imath) matrix: the transpose, whose first row is our
    # first column.
    # exrheader prints 4 rows of 4 in parentheses after the attribute's name and type.
    printed = header.split("worldToCamera (type m44f):")[1].split("(", 1)[1].split(")")[0]
    imath = np.array([float(x) for x in printed.split()]).reshape(4, 4)
    np.testing.assert_allclose(imath.T, world_to_camera, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("path", sorted(BAD_INPUTS.iterdir()), ids=lambda p: p.name)
def test_every_bad_input_raises_scene_error(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(quatrace.SceneError) as raised:
            quatrace.Scene.load(path)
    expected = path.read_bytes().split(b"\n")[0].decode().removeprefix("# expect: ")
    assert expected in str(raised.value)
    assert raised.value.path and raised.value.message


def test_errors_are_python_exceptions_with_their_parts():
    with pytest.raises(quatrace.SceneError) as raised:
        quatrace.Scene.from_toml('[camera]\nposition = [0, 0]\n')
    error = raised.value
    assert isinstance(error, ValueError)
    assert (error.path, error.location) == ("<toml text>", "line 2, column 12")
    assert str(error) == f"<toml text>: line 2, column 12: {error.message}"
    with pytest.raises(FileNotFoundError):
        quatrace.Scene.load("no/such/scene.toml")
    scene = quatrace.Scene.load(SCENES / "orbit.toml")
    with pytest.raises(ValueError, match="unknown channel 'Q'"):
        scene.render(channels=["Z", "Q"])
    with pytest.raises(ValueError, match="spp"):
        scene.render(spp=0)
    with pytest.raises(ValueError, match="width"):
        scene.with_camera(width=0)
    with pytest.raises(OverflowError):  # threads, like --threads, fits 16 bits
        scene.render(channels=["Z"], threads=1 << 20)


def test_threads_render_in_parallel_and_give_one_thread_s_arrays():
    scene = small(quatrace.Scene.load(SCENES / "orbit.toml"))
    alone = scene.render(channels=["Z", "N", "id"], threads=1)
    frames = [None] * 6
    with ThreadPoolExecutor(max_workers=3) as pool:
        renders = list(pool.map(lambda _: scene.render(channels=["Z", "N", "id"]), frames))
    for arrays in renders:
        assert_same_bytes(arrays, alone)
    # The GIL is released while rendering: another thread runs meanwhile.
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    ticker = threading.Thread(target=tick)
    ticker.start()
    start = time.perf_counter()
    big = quatrace.Scene.load(SCENES / "orbit.toml").with_camera(width=1280, height=720)
    big.render(spp=4)
    end = time.perf_counter()
    stop.set()
    ticker.join()
    assert sum(start < t < end for t in ticks) > 10


def test_ctrl_c_stops_a_render_and_raises_keyboard_interrupt():
    scene = quatrace.Scene.load(SCENES / "materials.toml").with_camera(width=1920, height=1080)
    start = time.perf_counter()
    scene.render(spp=1, channels=["R", "G", "B", "A"])
    one_sample = time.perf_counter() - start
    timer = threading.Timer(0.2, _thread.interrupt_main)
    timer.start()
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        scene.render(spp=64)  # some 64 times one sample's time
    stopped_after = time.perf_counter() - start
    timer.join()
    assert stopped_after < 0.2 + 4 * one_sample + 1.0, (stopped_after, one_sample)


def test_write_exr_round_trips_and_carries_the_camera(tmp_path):
    scene = small(quatrace.Scene.load(SCENES / "orbit.toml"))
    arrays = scene.render(channels=["R", "G", "B", "A", "Z", "N", "id"])
    path = tmp_path / "out.exr"
    quatrace.write_exr(path, arrays, camera=scene)
    assert_same_bytes(quatrace.read_exr(path), arrays)
    assert [p.name for p in tmp_path.iterdir()] == ["out.exr"]  # no temporary file left
    header = subprocess.run(["exrheader", str(path)], capture_output=True, text=True).stdout
    assert "quatrace.camera" in header and "worldToNDC" in header
    # Half floats are written as halves; float64 as float32.
    quatrace.write_exr(path, {"Y": np.full((2, 3), 0.5, np.float16), "Z": np.ones((2, 3))})
    back = quatrace.read_exr(path)
    assert back["Z"].dtype == np.float32 and back["Y"].tolist() == [[0.5] * 3] * 2
    with pytest.raises(ValueError, match="shape"):
        quatrace.write_exr(path, {"A": np.zeros((2, 3), np.float32), "Z": np.zeros((3, 2), np.float32)})
    with pytest.raises(TypeError):
        quatrace.write_exr(path, {"A": np.zeros((2, 2), np.int8)})
    # Never over a file the scene was read from.
    toml = tmp_path / "scene.toml"
    toml.write_text('[[mesh]]\nname = "c"\nbuiltin = "cube"\n[[instance]]\nmesh = "c"\n[image]\nwidth = 4\nheight = 3\n')
    scene_file = quatrace.Scene.load(toml)
    with pytest.raises(ValueError, match="reads"):
        quatrace.write_exr(toml, scene_file.render(channels=["Z"]), camera=scene_file)
    assert toml.read_text().startswith("[[mesh]]")
    (tmp_path / "a_file").write_text("")
    with pytest.raises(OSError):
        quatrace.write_exr(tmp_path / "a_file" / "x.exr", arrays)
    with pytest.raises(OSError):
        quatrace.read_exr(tmp_path / "missing.exr")


def test_depth_check_gives_the_cli_json_figures(tmp_path):
    scene = quatrace.Scene.load(SCENES / "orbit.toml")
    report = tmp_path / "r.json"
    cli("depth-check", SCENES / "orbit.toml", "--json", report, cwd=tmp_path)
    import json

    assert scene.depth_check() == json.loads(report.read_text())
    assert scene.depth_check(rel_tol=0.0)["rel_tol"] == 0.0
