"""quatrace: depth maps and depth checks from a quaternion-sandwich ray tracer, as numpy arrays.

Every function mirrors the command line: the same defaults, the same validation and the same
messages. Arrays are float32 of shape (H, W) (``id.instance``/``id.primitive`` uint32, ``N``
(H, W, 3)); ``Z`` is the planar view depth, +inf where nothing was hit.
"""

from os import PathLike
from typing import Any, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, "PathLike[str]"]
_Vec3 = Sequence[float]

class SceneError(ValueError):
    """A scene that cannot be used; ``str()`` is the line the command line prints."""

    path: str
    """The file the problem is in."""
    location: str
    """The field (``instance[3].rotation``) or place (``line 12, column 5``)."""
    message: str
    """What is wrong."""

class Scene:
    """A scene: loaded from TOML, OBJ or glTF. Immutable (``with_camera`` gives a new one)."""

    @staticmethod
    def load(path: _Path, camera: Union[str, int, None] = None, fps: Optional[float] = None) -> "Scene":
        """Loads a TOML scene, a glTF 2.0 file (.gltf, .glb) or a bare .obj, as ``quatrace render
        PATH``; ``camera`` and ``fps`` are ``--camera`` and ``--fps``. Raises ``SceneError``, or
        ``OSError`` when the file cannot be opened; warnings are ``UserWarning``s."""
    @staticmethod
    def from_toml(text: str, base_dir: _Path = ".") -> "Scene":
        """A scene from TOML text, its paths relative to ``base_dir``."""
    @property
    def position(self) -> tuple[float, float, float]:
        """The eye."""
    @property
    def rotation(self) -> tuple[float, float, float, float]:
        """The camera's unit quaternion, (x, y, z, w)."""
    @property
    def fov_y_deg(self) -> float: ...
    @property
    def theta_deg(self) -> float:
        """The sandwich angle; it changes no pixel."""
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def warnings(self) -> list[str]: ...
    def with_camera(
        self,
        position: Optional[_Vec3] = None,
        rotation: Optional[Sequence[float]] = None,
        look_at: Optional[_Vec3] = None,
        up: Optional[_Vec3] = None,
        fov_y_deg: Optional[float] = None,
        theta_deg: Optional[float] = None,
        width: Optional[int] = None,
        height: Optional[int] = None,
    ) -> "Scene":
        """This scene through another camera; what is left out stays as it is (``look_at`` with
        ``up`` in place of ``rotation``). Checked as a TOML [camera]."""
    def render(
        self,
        channels: Optional[Sequence[str]] = None,
        spp: Optional[int] = None,
        frame: Optional[float] = None,
        threads: Optional[int] = None,
    ) -> dict[str, npt.NDArray[Any]]:
        """Ray traces (``quatrace render``): the channels of its EXR, bit for bit (default: all
        but ``distance``). Releases the GIL; Ctrl-C raises KeyboardInterrupt within a tile."""
    def raster(
        self,
        channels: Optional[Sequence[str]] = None,
        frame: Optional[float] = None,
        threads: Optional[int] = None,
    ) -> dict[str, npt.NDArray[Any]]:
        """Rasterizes (``quatrace raster``, headlit), as ``render``."""
    def depth_check(
        self,
        rel_tol: float = 1e-5,
        coverage_tol: float = 1e-4,
        frame: Optional[float] = None,
        threads: Optional[int] = None,
    ) -> dict[str, Any]:
        """Both paths compared (``quatrace depth-check``): the dict ``--json`` writes."""
    def camera_matrices(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(world_to_camera, world_to_ndc), 4×4 for column vectors, as in the EXR header:
        ``inv(world_to_ndc) @ [(i + .5)/W, (j + .5)/H, 1/Z, 1]`` is pixel (i, j)'s hit point."""

def write_exr(path: _Path, channels: dict[str, npt.ArrayLike], camera: Optional[Scene] = None) -> None:
    """Writes arrays as an OpenEXR file, atomically, with ``camera``'s header if given (never over
    one of ``camera``'s scene files)."""

def read_exr(path: _Path) -> dict[str, npt.NDArray[Any]]:
    """Reads an OpenEXR file's first layer (``N.X N.Y N.Z`` together as ``N``)."""
