//! The Python package `quatrace`: scenes, renders and depth checks as numpy arrays, through the
//! library crate — the same loading, validation, kernels and EXR writer as the command line.

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{IntoPyDict, PyDict, PySlice};
use quatrace::accel::{Accel, BvhQuality};
use quatrace::depth_check::{compare, CheckReport};
use quatrace::film::{camera_attributes, world_to_camera, world_to_ndc};
use quatrace::film::{
    write_exr_channels, Channel, ChannelSet, Compression, ExrOptions, Film, Tile,
};
use quatrace::memory;
use quatrace::scene::gltf::{CameraChoice, GltfOptions};
use quatrace::scene::Lighting;
use quatrace::scene::{check_image_size, CameraParts, LoadBudget, MAX_SAMPLES_PER_PIXEL};
use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

pyo3::create_exception!(
    quatrace,
    SceneError,
    PyValueError,
    "A scene that cannot be used: `.path` is the file, `.location` the field \
     (`instance[3].rotation`) or place (`line 12, column 5`), `.message` what is wrong; `str()` \
     is the line the command line prints."
);

/// The library's scene error as a Python `SceneError` with its parts as attributes.
fn scene_error(py: Python<'_>, error: quatrace::scene::SceneError) -> PyErr {
    let err = SceneError::new_err(error.to_string());
    let value = err.value(py);
    let parts = [
        ("path", error.file.display().to_string()),
        ("location", error.location),
        ("message", error.message),
    ];
    for (name, text) in parts {
        if let Err(e) = value.setattr(name, text) {
            return e;
        }
    }
    err
}

/// `OSError(errno, strerror, filename)`, which Python turns into `FileNotFoundError` and the like.
fn os_error(path: &Path, error: &std::io::Error) -> PyErr {
    let errno = error.raw_os_error().unwrap_or(0);
    // Python's strerror, without Rust's " (os error N)".
    let text = error.to_string();
    let strerror = text.split(" (os error").next().unwrap_or(&text).to_string();
    PyOSError::new_err((errno, strerror, path.display().to_string()))
}

/// Issues each of the library's warnings as a Python `UserWarning`.
fn warn_all(py: Python<'_>, warnings: &[String]) -> PyResult<()> {
    let module = py.import("warnings")?;
    for warning in warnings {
        let stacklevel = [("stacklevel", 2)].into_py_dict(py)?;
        module.call_method("warn", (warning.as_str(),), Some(&stacklevel))?;
    }
    Ok(())
}

/// A `camera` argument: a camera or node name, or an index into `cameras[]`.
fn camera_choice(camera: Option<&Bound<'_, PyAny>>) -> PyResult<CameraChoice> {
    let Some(camera) = camera else {
        return Ok(CameraChoice::First);
    };
    if let Ok(index) = camera.extract::<u64>() {
        return Ok(CameraChoice::Named(index.to_string()));
    }
    camera
        .extract::<String>()
        .map(CameraChoice::Named)
        .map_err(|_| PyTypeError::new_err("camera: a camera or node name (str) or index (int)"))
}

/// The channels asked for (the command line's `--channels`; `None`: its default).
fn channel_set(channels: Option<Vec<String>>) -> PyResult<ChannelSet> {
    match channels {
        None => Ok(ChannelSet::DEFAULT),
        Some(names) => ChannelSet::parse(&names.join(","))
            .map_err(|m| PyValueError::new_err(format!("channels: {m}"))),
    }
}

/// Runs `work` off the GIL in a pool of `threads` (default: every core) while this thread
/// watches for Python signals: a Ctrl-C sets the flag `work` stops at (within a tile) and is
/// raised as `KeyboardInterrupt` once it has.
fn interruptible<T: Send>(
    py: Python<'_>,
    threads: Option<u16>,
    work: impl FnOnce(&AtomicBool) -> Option<T> + Send,
) -> PyResult<T> {
    let pool = match threads {
        Some(0) => return Err(PyValueError::new_err("threads: must be at least 1")),
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(usize::from(n))
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("cannot start {n} threads: {e}")))?,
        ),
        None => None,
    };
    let stop = AtomicBool::new(false);
    let mut interrupt = None;
    let outcome = py.detach(|| {
        std::thread::scope(|scope| {
            let (done, finished) = std::sync::mpsc::channel();
            let stop = &stop;
            let worker = scope.spawn(move || {
                let result = match &pool {
                    Some(pool) => pool.install(|| work(stop)),
                    None => work(stop),
                };
                let _ = done.send(());
                result
            });
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
                finished.recv_timeout(Duration::from_millis(50))
            {
                if interrupt.is_none() {
                    if let Err(signal) = Python::attach(|py| py.check_signals()) {
                        interrupt = Some(signal);
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            }
            worker.join()
        })
    });
    match (outcome, interrupt) {
        (_, Some(signal)) => Err(signal),
        (Ok(Some(result)), None) => Ok(result),
        (Ok(None), None) => Err(PyRuntimeError::new_err("the work stopped unasked")),
        (Err(_), None) => Err(PyRuntimeError::new_err(
            "internal error: quatrace panicked (please report it with the scene)",
        )),
    }
}

/// The film's channels as arrays of shape (H, W) under their plain names (float32, ids uint32),
/// the three normal components together as `N` of shape (H, W, 3); misses as the command line
/// writes them by default (`Z`, `distance`: +inf).
fn film_arrays<'py>(py: Python<'py>, mut film: Film) -> PyResult<Bound<'py, PyDict>> {
    use exr::prelude::FlatSamples;
    let (h, w) = (film.height as usize, film.width as usize);
    let shape_error = |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(e.to_string());
    let dict = PyDict::new(py);
    let channels = film.channels;
    let normals = [Channel::NormalX, Channel::NormalY, Channel::NormalZ];
    let whole_normal = normals.iter().all(|&c| channels.contains(c));
    for channel in channels.iter() {
        if whole_normal && normals.contains(&channel) {
            continue;
        }
        let name = channel.plain_name();
        match film.take(channel, f32::INFINITY, false) {
            FlatSamples::F32(v) => {
                let array = Array2::from_shape_vec((h, w), v).map_err(shape_error)?;
                dict.set_item(name, array.into_pyarray(py))?;
            }
            FlatSamples::U32(v) => {
                let array = Array2::from_shape_vec((h, w), v).map_err(shape_error)?;
                dict.set_item(name, array.into_pyarray(py))?;
            }
            FlatSamples::F16(_) => unreachable!("no channel is taken as half here"),
        }
    }
    if whole_normal {
        let [x, y, z] = &film.normal;
        dict.set_item("N", normal_array([x, y, z], h, w).into_pyarray(py))?;
    }
    Ok(dict)
}

/// The normal's three planes (each H × W, row-major) as one array of shape (H, W, 3).
fn normal_array(planes: [&[f32]; 3], h: usize, w: usize) -> Array3<f32> {
    Array3::from_shape_fn((h, w, 3), |(j, i, k)| planes[k][j * w + i])
}

/// A scene: loaded from TOML, OBJ or glTF, or moved to another camera. Immutable: `with_camera`
/// gives a new one, so scenes may be shared by threads.
#[pyclass(name = "Scene", module = "quatrace", frozen)]
struct PyScene {
    scene: Arc<quatrace::scene::Scene>,
    /// The BVH of each quality, built by the first `render` that needs it and shared with the
    /// scenes `with_camera` makes (a camera does not change it).
    accels: Arc<[OnceLock<Accel>; 2]>,
}

/// Which of the two paths makes an image.
#[derive(Clone, Copy, PartialEq)]
enum Method {
    RayTrace,
    Rasterize,
}

impl PyScene {
    fn new(scene: quatrace::scene::Scene) -> Self {
        Self {
            scene: Arc::new(scene),
            accels: Arc::new([OnceLock::new(), OnceLock::new()]),
        }
    }

    /// The scene as the command line would make its image: at `frame`, with `spp`, without the
    /// lights when no colour is computed (they change nothing else); and a memory check as the
    /// command line's.
    fn posed(
        &self,
        frame: Option<f64>,
        spp: Option<u32>,
        channels: ChannelSet,
        paths: memory::Paths,
    ) -> PyResult<Cow<'_, quatrace::scene::Scene>> {
        let mut scene = Cow::Borrowed(self.scene.as_ref());
        if let Some(frame) = frame {
            if !frame.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "frame: {frame} is not finite"
                )));
            }
            scene.to_mut().set_frame(frame);
        }
        if let Some(spp) = spp {
            if !(1..=MAX_SAMPLES_PER_PIXEL).contains(&spp) {
                return Err(PyValueError::new_err(format!(
                    "spp: {spp} is not in 1..={MAX_SAMPLES_PER_PIXEL}"
                )));
            }
            scene.to_mut().lighting.samples_per_pixel = spp;
        }
        if !channels.has_color() && scene.lighting.traces_single_rays() {
            scene.to_mut().lighting = Lighting::default();
        }
        let estimate = memory::estimate(&scene, paths);
        memory::check(&estimate, memory::default_limit()).map_err(PyMemoryError::new_err)?;
        Ok(scene)
    }

    /// The film of `channels` by `method`, made off the GIL, interruptible.
    fn film(
        &self,
        py: Python<'_>,
        method: Method,
        channels: ChannelSet,
        (spp, frame, threads): (Option<u32>, Option<f64>, Option<u16>),
    ) -> PyResult<Film> {
        let paths = memory::Paths {
            ray_trace: method == Method::RayTrace,
            rasterize: method == Method::Rasterize,
        };
        let scene = self.posed(frame, spp, channels, paths)?;
        // The cached BVH is of the instances and meshes as loaded: a frame that moves them (or
        // poses a skinned or morphed mesh) needs its own.
        let animation = &scene.animation;
        let moved = frame.is_some()
            && !(animation.instances.is_empty() && animation.deformations.is_empty());
        let scene = scene.as_ref();
        let window = Tile::full(scene.camera.width, scene.camera.height);
        let progress = indicatif::ProgressBar::hidden();
        interruptible(py, threads, |stop| match method {
            Method::RayTrace => {
                let quality = BvhQuality::default_for(scene);
                let build = || Accel::build(scene, quality.settings());
                let own;
                let accel = if moved {
                    own = build();
                    &own
                } else {
                    self.accels[quality as usize].get_or_init(build)
                };
                quatrace::render::render_window_until(
                    scene, accel, &progress, channels, window, stop,
                )
            }
            Method::Rasterize => {
                quatrace::raster::rasterize_window_until(scene, &progress, channels, window, stop)
            }
        })
    }
}

#[pymethods]
impl PyScene {
    /// Loads a scene file: TOML, glTF 2.0 (`.gltf`, `.glb`) or a bare `.obj`, as `quatrace render
    /// PATH` does (`camera`: `--camera`, a glTF camera's name or index; `fps`: `--fps`). Its
    /// warnings are issued as `UserWarning`s.
    #[staticmethod]
    #[pyo3(signature = (path, camera=None, fps=None))]
    fn load(
        py: Python<'_>,
        path: PathBuf,
        camera: Option<&Bound<'_, PyAny>>,
        fps: Option<f64>,
    ) -> PyResult<Self> {
        if let Err(e) = std::fs::metadata(&path) {
            return Err(os_error(&path, &e));
        }
        if let Some(fps) = fps.filter(|f| !(*f > 0.0 && f.is_finite())) {
            return Err(PyValueError::new_err(format!(
                "fps: must be a finite number greater than 0, got {fps}"
            )));
        }
        let options = GltfOptions {
            camera: camera_choice(camera)?,
            fps,
            allow_outside_uris: false,
        };
        let budget = LoadBudget::new(memory::default_limit());
        let loaded = py.detach(|| quatrace::scene::Scene::load_with(&path, budget, &options));
        let scene = loaded.map_err(|e| scene_error(py, e))?;
        warn_all(py, &scene.warnings)?;
        Ok(Self::new(scene))
    }

    /// A scene from TOML text; its mesh and texture paths are relative to `base_dir`.
    #[staticmethod]
    #[pyo3(signature = (text, base_dir=PathBuf::from(".")))]
    fn from_toml(py: Python<'_>, text: &str, base_dir: PathBuf) -> PyResult<Self> {
        let file = Path::new("<toml text>");
        let parsed = py.detach(|| quatrace::scene::Scene::from_toml(text, file, &base_dir));
        let scene = parsed.map_err(|e| scene_error(py, e))?;
        warn_all(py, &scene.warnings)?;
        Ok(Self::new(scene))
    }

    /// The eye `E`, `(x, y, z)`.
    #[getter]
    fn position(&self) -> (f64, f64, f64) {
        self.scene.camera.position.into()
    }

    /// The camera's unit quaternion, `(x, y, z, w)`.
    #[getter]
    fn rotation(&self) -> (f64, f64, f64, f64) {
        let [x, y, z, w] = self.scene.camera.orientation.to_xyzw();
        (x, y, z, w)
    }

    /// The vertical field of view, in degrees.
    #[getter]
    fn fov_y_deg(&self) -> f64 {
        self.scene.camera.fov_y.to_degrees()
    }

    /// The sandwich angle θ, in degrees (it changes no pixel).
    #[getter]
    fn theta_deg(&self) -> f64 {
        self.scene.camera.theta.to_degrees()
    }

    /// The image width, in pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.scene.camera.width
    }

    /// The image height, in pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.scene.camera.height
    }

    /// The warnings the scene was loaded with.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.scene.warnings.clone()
    }

    /// A new scene, this one seen through another camera: each argument left out keeps this
    /// camera's value (`look_at`, with `up`, in place of `rotation`), checked as a TOML
    /// `[camera]` is; `width`/`height` as `--width`/`--height`.
    #[pyo3(signature = (position=None, rotation=None, look_at=None, up=None, fov_y_deg=None,
                        theta_deg=None, width=None, height=None))]
    #[allow(clippy::too_many_arguments)]
    fn with_camera(
        &self,
        py: Python<'_>,
        position: Option<[f64; 3]>,
        rotation: Option<[f64; 4]>,
        look_at: Option<[f64; 3]>,
        up: Option<[f64; 3]>,
        fov_y_deg: Option<f64>,
        theta_deg: Option<f64>,
        width: Option<u32>,
        height: Option<u32>,
    ) -> PyResult<Self> {
        let current = &self.scene.camera;
        let parts = CameraParts {
            position: position.unwrap_or(current.position.to_array()),
            rotation,
            look_at,
            up,
            fov_y_deg,
            theta_deg,
        };
        let moved = (position, rotation, look_at, up, fov_y_deg, theta_deg) != Default::default();
        let (mut scene, warnings) = if moved {
            (self.scene)
                .with_camera(Path::new("<with_camera>"), &parts)
                .map_err(|e| scene_error(py, e))?
        } else {
            ((*self.scene).clone(), Vec::new())
        };
        if width.is_some() || height.is_some() {
            let w = width.unwrap_or(current.width);
            let h = height.unwrap_or(current.height);
            check_image_size(w, h)
                .map_err(|(field, m)| PyValueError::new_err(format!("{field}: {m}")))?;
            scene.set_resolution(w, h);
        }
        warn_all(py, &warnings)?;
        Ok(Self {
            scene: Arc::new(scene),
            accels: Arc::clone(&self.accels),
        })
    }

    /// Ray traces the scene (`quatrace render`): a dict of numpy arrays, one per channel (default:
    /// all but `distance`, as `--channels`), each of shape (H, W) (float32; `id.*` uint32; `N`
    /// (H, W, 3)), equal bit for bit to the channels of the EXR `render` writes with the same
    /// options. Releases the GIL; Ctrl-C stops it within a tile and raises `KeyboardInterrupt`.
    #[pyo3(signature = (channels=None, spp=None, frame=None, threads=None))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        channels: Option<Vec<String>>,
        spp: Option<u32>,
        frame: Option<f64>,
        threads: Option<u16>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let channels = channel_set(channels)?;
        let film = self.film(py, Method::RayTrace, channels, (spp, frame, threads))?;
        film_arrays(py, film)
    }

    /// Rasterizes the scene (`quatrace raster`, the forward sandwich, headlit): as `render`.
    #[pyo3(signature = (channels=None, frame=None, threads=None))]
    fn raster<'py>(
        &self,
        py: Python<'py>,
        channels: Option<Vec<String>>,
        frame: Option<f64>,
        threads: Option<u16>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let channels = channel_set(channels)?;
        let film = self.film(py, Method::Rasterize, channels, (None, frame, threads))?;
        film_arrays(py, film)
    }

    /// Both paths, compared pixel by pixel (`quatrace depth-check`): the dict `depth-check
    /// --json` writes (`both`, `ray_only`, `raster_only`, `max_rel_error`, …, `pass`).
    #[pyo3(signature = (rel_tol=1e-5, coverage_tol=1e-4, frame=None, threads=None))]
    fn depth_check<'py>(
        &self,
        py: Python<'py>,
        rel_tol: f64,
        coverage_tol: f64,
        frame: Option<f64>,
        threads: Option<u16>,
    ) -> PyResult<Bound<'py, PyAny>> {
        for (name, tol) in [("rel_tol", rel_tol), ("coverage_tol", coverage_tol)] {
            if !(tol >= 0.0 && tol.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "{name}: must be a finite number ≥ 0, got {tol}"
                )));
            }
        }
        let depths = ChannelSet::of(&[Channel::A, Channel::Z]);
        let options = (None, frame, threads);
        let ray = self.film(py, Method::RayTrace, depths, options)?;
        let raster = self.film(py, Method::Rasterize, depths, options)?;
        let comparison = compare(&ray, &raster);
        let report = CheckReport {
            comparison: &comparison,
            rel_tol,
            coverage_tol,
            pass: comparison.passes(rel_tol, coverage_tol),
        };
        let json =
            serde_json::to_string(&report).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        py.import("json")?.call_method1("loads", (json,))
    }

    /// `(world_to_camera, world_to_ndc)`: the EXR header's `worldToCamera` and `worldToNDC` as
    /// 4×4 float64 arrays for column vectors (`p_camera = M @ [x, y, z, 1]`). Camera space is
    /// RenderMan's (x right, y up, z forward: z is the planar depth `Z`); after the divide, NDC
    /// has (0, 0) at the image's top-left corner and (1, 1) at its bottom-right, and z = 1/Z, so
    /// that `inv(world_to_ndc) @ [x, y, 1/Z, 1]` is the hit point (homogeneously).
    fn camera_matrices<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let camera = &self.scene.camera;
        let rows = |m: glam::DMat4| {
            let rows = m.transpose().to_cols_array();
            Array2::from_shape_vec((4, 4), rows.to_vec()).map(|a| a.into_pyarray(py).into_any())
        };
        let shape = |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(e.to_string());
        Ok((
            rows(world_to_camera(camera)).map_err(shape)?,
            rows(world_to_ndc(camera)).map_err(shape)?,
        ))
    }

    fn __repr__(&self) -> String {
        let c = &self.scene.camera;
        format!(
            "quatrace.Scene({} meshes, {} instances, {}×{}, camera at {:?})",
            self.scene.meshes.len(),
            self.scene.instances.len(),
            c.width,
            c.height,
            c.position.to_array()
        )
    }
}

/// One array of `write_exr`'s dict as EXR samples (float32 as is, float16 as half, uint32 as
/// ids, other floats converted to float32), with its (H, W).
fn samples_of(
    name: &str,
    array: &Bound<'_, PyAny>,
) -> PyResult<(exr::prelude::FlatSamples, (usize, usize))> {
    use exr::prelude::FlatSamples;
    let numpy = array.py().import("numpy")?;
    let array = numpy.call_method1("ascontiguousarray", (array,))?;
    let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    let size: usize = array.getattr("dtype")?.getattr("itemsize")?.extract()?;
    let array = match (kind.as_str(), size) {
        ("f", 2) | ("f", 4) | ("u", 4) => array,
        ("f", _) => array.call_method1("astype", ("float32",))?,
        _ => {
            return Err(PyTypeError::new_err(format!(
                "{name}: an array of float32, float16 or uint32, not {kind}{size}"
            )))
        }
    };
    let untyped = array.cast::<numpy::PyUntypedArray>()?;
    let shape = untyped.shape();
    let [h, w] = shape else {
        return Err(PyValueError::new_err(format!(
            "{name}: an array of shape (H, W), not {shape:?}"
        )));
    };
    let (h, w) = (*h, *w);
    let samples = if let Ok(a) = array.cast::<PyArrayDyn<f32>>() {
        FlatSamples::F32(a.to_vec()?)
    } else if let Ok(a) = array.cast::<PyArrayDyn<u32>>() {
        FlatSamples::U32(a.to_vec()?)
    } else {
        let bits: Vec<u16> = array
            .call_method1("view", ("uint16",))?
            .cast::<PyArrayDyn<u16>>()?
            .to_vec()?;
        FlatSamples::F16(bits.into_iter().map(exr::prelude::f16::from_bits).collect())
    };
    Ok((samples, (h, w)))
}

/// Writes `channels` (name → array of shape (H, W); `N` of shape (H, W, 3) as `N.X N.Y N.Z`) as
/// an OpenEXR file with the command line's writer: atomically (a temporary file renamed), RLE,
/// and with `camera`'s header (`worldToCamera`, `worldToNDC`, `quatrace.camera`) if given; never
/// over one of `camera`'s scene files (a `ValueError`, nothing written).
#[pyfunction]
#[pyo3(signature = (path, channels, camera=None))]
fn write_exr(
    py: Python<'_>,
    path: PathBuf,
    channels: &Bound<'_, PyDict>,
    camera: Option<&PyScene>,
) -> PyResult<()> {
    let mut named = Vec::new();
    let mut size = None;
    for (key, value) in channels.iter() {
        let name: String = key.extract()?;
        let planes: Vec<(String, Bound<'_, PyAny>)> = if name == "N" {
            ["X", "Y", "Z"]
                .iter()
                .enumerate()
                .map(|(k, axis)| {
                    let all = || PySlice::full(py);
                    Ok((format!("N.{axis}"), value.get_item((all(), all(), k))?))
                })
                .collect::<PyResult<_>>()?
        } else {
            vec![(name, value)]
        };
        for (name, plane) in planes {
            let (samples, shape) = samples_of(&name, &plane)?;
            if size.is_some_and(|s| s != shape) {
                return Err(PyValueError::new_err(format!(
                    "{name}: shape {shape:?}, but the other channels are {:?}",
                    size.unwrap_or_default()
                )));
            }
            size = Some(shape);
            named.push((name, samples));
        }
    }
    let Some((h, w)) = size else {
        return Err(PyValueError::new_err("channels: no channel to write"));
    };
    let window = Tile::full(w as u32, h as u32);
    let attributes = match camera {
        Some(scene) => {
            let c = &scene.scene.camera;
            if (c.width as usize, c.height as usize) != (w, h) {
                return Err(PyValueError::new_err(format!(
                    "the arrays are {w}×{h} but the camera's image is {}×{}",
                    c.width, c.height
                )));
            }
            // As for the CLI's outputs: never over a file the scene was read from.
            let output = [quatrace::outputs::OutputFile::new(&path, "path")];
            quatrace::outputs::check_outputs(&output, &scene.scene.inputs)
                .map_err(PyValueError::new_err)?;
            camera_attributes(c, &ExrOptions::default(), "", window)
        }
        None => exr::prelude::LayerAttributes::default(),
    };
    let written = py.detach(|| {
        let channels = named.iter().map(|(n, s)| (n.as_str(), s.clone())).collect();
        write_exr_channels(
            &path,
            window,
            (w as u32, h as u32),
            channels,
            attributes,
            Compression::Rle,
        )
    });
    written.map_err(|e| match e.downcast_ref::<std::io::Error>() {
        Some(io) => os_error(&path, io),
        None => PyOSError::new_err(format!("{}: {e:#}", path.display())),
    })
}

/// Reads an OpenEXR file's first layer: a dict of numpy arrays of shape (H, W) of its data
/// window (float32, halves widened; uint32), with `N.X N.Y N.Z` together as `N` (H, W, 3).
#[pyfunction]
fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    use exr::prelude::*;
    let read = py.detach(|| {
        read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .first_valid_layer()
            .all_attributes()
            .from_file(&path)
    });
    let image = read.map_err(|e| match e {
        exr::error::Error::Io(io) => os_error(&path, &io),
        other => PyValueError::new_err(format!(
            "{}: not a readable OpenEXR file: {other}",
            path.display()
        )),
    })?;
    let layer = image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    let shape_error = |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(e.to_string());
    let dict = PyDict::new(py);
    let mut normal: [Option<Vec<f32>>; 3] = [None, None, None];
    for channel in layer.channel_data.list {
        let name = channel.name.to_string();
        let axis = ["N.X", "N.Y", "N.Z"].iter().position(|n| *n == name);
        let floats: Vec<f32> = match channel.sample_data {
            FlatSamples::U32(ids) => {
                let array = Array2::from_shape_vec((h, w), ids).map_err(shape_error)?;
                dict.set_item(name, array.into_pyarray(py))?;
                continue;
            }
            FlatSamples::F32(v) => v,
            FlatSamples::F16(v) => v.into_iter().map(f32::from).collect(),
        };
        match axis {
            Some(k) => normal[k] = Some(floats),
            None => {
                let array = Array2::from_shape_vec((h, w), floats).map_err(shape_error)?;
                dict.set_item(name, array.into_pyarray(py))?;
            }
        }
    }
    if let [Some(x), Some(y), Some(z)] = &normal {
        dict.set_item("N", normal_array([x, y, z], h, w).into_pyarray(py))?;
    } else {
        for (name, plane) in ["N.X", "N.Y", "N.Z"].iter().zip(normal) {
            if let Some(v) = plane {
                let array = Array2::from_shape_vec((h, w), v).map_err(shape_error)?;
                dict.set_item(*name, array.into_pyarray(py))?;
            }
        }
    }
    Ok(dict)
}

/// quatrace: depth maps and depth checks from a quaternion-sandwich ray tracer, as numpy arrays.
#[pymodule]
#[pyo3(name = "quatrace")]
fn quatrace_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    m.add("SceneError", m.py().get_type::<SceneError>())?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    Ok(())
}
