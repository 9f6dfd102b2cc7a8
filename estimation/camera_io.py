"""Load and save cameras and stereo rigs: OpenCV FileStorage YAML, and ROS ``camera_info`` YAML.

- OpenCV FileStorage (read and written through ``cv2.FileStorage``, so OpenCV tools read our files):
  one camera: ``image_width, image_height, camera_matrix, distortion_coefficients``;
  a stereo rig: ``image_width, image_height, K1, D1, K2, D2, R, T`` (the names of OpenCV's
  ``stereo_calib`` sample), with ``R, T`` = ``T_er_ee`` (``p_er = R p_ee + T``, T in metres).
- ROS ``camera_info`` YAML (the format of ``camera_calibration_parsers``), one file per camera, with the
  rectification ``R`` and the rectified projection ``P``. A stereo pair is stored as two such files; the
  extrinsics are recovered from them as ``R = R2^T R1`` and ``T = R2^T K2'^-1 P2[:, 3]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from estimation.camera import CameraIntrinsics, StereoRig
from planner import frames
from planner.errors import ConfigError

_ROS_DISTORTION_MODELS = {5: "plumb_bob", 8: "rational_polynomial"}


# ----------------------------------------------------------------------------------------- OpenCV YAML


def _fs_open(path: Path, mode: int) -> cv2.FileStorage:
    fs = cv2.FileStorage(str(path), mode)
    if not fs.isOpened():
        raise ConfigError(str(path), None, "a readable OpenCV FileStorage file" if mode == cv2.FILE_STORAGE_READ
                          else "a writable path")
    return fs


def _fs_mat(fs: cv2.FileStorage, path: Path, key: str, shape: tuple[int, ...] | None) -> NDArray[np.float64]:
    node = fs.getNode(key)
    if node.empty():
        raise ConfigError(f"{path}:{key}", None, "an opencv-matrix")
    m = node.mat()
    if m is None:
        raise ConfigError(f"{path}:{key}", node.string() or node.real(), "an opencv-matrix")
    m = np.asarray(m, dtype=np.float64)
    if shape is not None:
        if m.size != int(np.prod(shape)):
            raise ConfigError(f"{path}:{key}", m.shape, f"a matrix with {int(np.prod(shape))} entries {shape}")
        m = m.reshape(shape)
    return m


def _fs_int(fs: cv2.FileStorage, path: Path, key: str) -> int:
    node = fs.getNode(key)
    if node.empty() or not node.isInt():
        raise ConfigError(f"{path}:{key}", None if node.empty() else node.real(), "an integer [px]")
    return int(node.real())


def save_camera_opencv(path: str | Path, camera: CameraIntrinsics) -> None:
    """Write one camera as OpenCV FileStorage YAML (the layout of OpenCV's calibration sample)."""
    path = Path(path)
    fs = _fs_open(path, cv2.FILE_STORAGE_WRITE)
    fs.write("camera_name", camera.name)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("camera_matrix", np.asarray(camera.K))
    fs.write("distortion_coefficients", np.asarray(camera.dist).reshape(1, -1))
    fs.release()


def load_camera_opencv(path: str | Path) -> CameraIntrinsics:
    """Read one camera written by `save_camera_opencv` (or OpenCV's calibration sample)."""
    path = Path(path)
    fs = _fs_open(path, cv2.FILE_STORAGE_READ)
    try:
        name_node = fs.getNode("camera_name")
        name = name_node.string() if not name_node.empty() else path.stem
        return CameraIntrinsics(
            _fs_int(fs, path, "image_width"), _fs_int(fs, path, "image_height"),
            _fs_mat(fs, path, "camera_matrix", (3, 3)), _fs_mat(fs, path, "distortion_coefficients", None).ravel(),
            name,
        )
    finally:
        fs.release()


def save_stereo_opencv(path: str | Path, rig: StereoRig) -> None:
    """Write a stereo rig as OpenCV FileStorage YAML: ``K1, D1, K2, D2, R, T`` and the image size."""
    path = Path(path)
    fs = _fs_open(path, cv2.FILE_STORAGE_WRITE)
    fs.writeComment("Stereo rig. Frames: ee = left camera, er = right camera; p_er = R p_ee + T, T in metres.")
    fs.write("image_width", rig.left.width)
    fs.write("image_height", rig.left.height)
    fs.write("K1", np.asarray(rig.left.K))
    fs.write("D1", np.asarray(rig.left.dist).reshape(1, -1))
    fs.write("K2", np.asarray(rig.right.K))
    fs.write("D2", np.asarray(rig.right.dist).reshape(1, -1))
    fs.write("R", np.asarray(rig.T_er_ee[:3, :3]))
    fs.write("T", np.asarray(rig.T_er_ee[:3, 3]).reshape(3, 1))
    fs.release()


def load_stereo_opencv(path: str | Path) -> StereoRig:
    """Read a stereo rig written by `save_stereo_opencv`."""
    path = Path(path)
    fs = _fs_open(path, cv2.FILE_STORAGE_READ)
    try:
        w, h = _fs_int(fs, path, "image_width"), _fs_int(fs, path, "image_height")
        left = CameraIntrinsics(w, h, _fs_mat(fs, path, "K1", (3, 3)), _fs_mat(fs, path, "D1", None).ravel(), "left")
        right = CameraIntrinsics(w, h, _fs_mat(fs, path, "K2", (3, 3)), _fs_mat(fs, path, "D2", None).ravel(),
                                 "right")
        T = frames.transform(_fs_mat(fs, path, "R", (3, 3)), _fs_mat(fs, path, "T", (3,)))
    finally:
        fs.release()
    return StereoRig(left, right, T)


# ------------------------------------------------------------------------------------ ROS camera_info


@dataclass(frozen=True, eq=False)
class CameraInfo:
    """The content of one ROS ``camera_info`` file: the camera, its rectification and its projection.

    Attributes:
        camera: intrinsics and distortion.
        R_rect: rotation from the camera frame to the rectified frame (identity for a monocular camera).
        P: 3x4 projection of the rectified camera [px] (``P[0, 3] = -fx' * baseline`` for a right camera).
    """

    camera: CameraIntrinsics
    R_rect: NDArray[np.float64]
    P: NDArray[np.float64]


def _ros_matrix(m: NDArray[np.float64]) -> dict[str, object]:
    m = np.atleast_2d(np.asarray(m, dtype=np.float64))
    return {"rows": int(m.shape[0]), "cols": int(m.shape[1]), "data": [float(x) for x in m.ravel()]}


def save_camera_info(path: str | Path, camera: CameraIntrinsics, R_rect: NDArray[np.float64] | None = None,
                     P: NDArray[np.float64] | None = None) -> None:
    """Write a ROS ``camera_info`` YAML. Without `R_rect` / `P`: identity and ``[K | 0]`` (monocular)."""
    n = camera.dist.shape[0]
    dist = np.zeros(5) if n == 4 else camera.dist
    if n == 4:
        dist[:4] = camera.dist
    data = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera.name,
        "camera_matrix": _ros_matrix(camera.K),
        "distortion_model": _ROS_DISTORTION_MODELS[dist.shape[0]],
        "distortion_coefficients": _ros_matrix(dist.reshape(1, -1)),
        "rectification_matrix": _ros_matrix(np.eye(3) if R_rect is None else R_rect),
        "projection_matrix": _ros_matrix(np.hstack([camera.K, np.zeros((3, 1))]) if P is None else P),
    }
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


def _ros_get(data: dict[str, object], path: Path, key: str, shape: tuple[int, int] | None) -> NDArray[np.float64]:
    node = data.get(key)
    if not isinstance(node, dict) or "data" not in node:
        raise ConfigError(f"{path}:{key}", node, "a mapping with rows, cols, data")
    try:
        m = np.asarray(node["data"], dtype=np.float64)
        rows, cols = int(node["rows"]), int(node["cols"])
    except (TypeError, ValueError, KeyError) as exc:
        raise ConfigError(f"{path}:{key}", node, "numeric rows, cols and data") from exc
    if m.size != rows * cols or (shape is not None and (rows, cols) != shape) or not np.isfinite(m).all():
        raise ConfigError(f"{path}:{key}", node, f"{shape or 'rows x cols'} finite entries")
    return m.reshape(rows, cols)


def load_camera_info(path: str | Path) -> CameraInfo:
    """Read a ROS ``camera_info`` YAML file (plumb_bob or rational_polynomial distortion)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(str(path), None, f"a readable camera_info YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(str(path), data, "a YAML mapping")
    for key in ("image_width", "image_height"):
        if not isinstance(data.get(key), int) or data[key] <= 0:
            raise ConfigError(f"{path}:{key}", data.get(key), "a positive integer [px]")
    model = data.get("distortion_model", "plumb_bob")
    if model not in _ROS_DISTORTION_MODELS.values():
        raise ConfigError(f"{path}:distortion_model", model, f"one of {sorted(_ROS_DISTORTION_MODELS.values())}")
    camera = CameraIntrinsics(
        data["image_width"], data["image_height"], _ros_get(data, path, "camera_matrix", (3, 3)),
        _ros_get(data, path, "distortion_coefficients", None).ravel(), str(data.get("camera_name", path.stem)),
    )
    return CameraInfo(camera, _ros_get(data, path, "rectification_matrix", (3, 3)),
                      _ros_get(data, path, "projection_matrix", (3, 4)))


def save_stereo_camera_info(path_left: str | Path, path_right: str | Path, rig: StereoRig) -> None:
    """Write a stereo rig as a pair of ROS ``camera_info`` files, with the rig's rectification (alpha 0)."""
    rect = rig.rectify(alpha=0.0)
    save_camera_info(path_left, rig.left, rect.R_left, rect.P_left)
    save_camera_info(path_right, rig.right, rect.R_right, rect.P_right)


def load_stereo_camera_info(path_left: str | Path, path_right: str | Path) -> StereoRig:
    """Read a stereo rig from two ROS ``camera_info`` files, recovering ``T_er_ee`` from R1, R2 and P2."""
    left, right = load_camera_info(path_left), load_camera_info(path_right)
    # Rectified frames differ by a pure translation t_rect: P2 = K2' [I | t_rect], so t_rect = K2'^-1 P2[:, 3].
    t_rect = np.linalg.solve(right.P[:, :3], right.P[:, 3]) - np.linalg.solve(left.P[:, :3], left.P[:, 3])
    R = right.R_rect.T @ left.R_rect
    t = right.R_rect.T @ t_rect
    return StereoRig(left.camera, right.camera, frames.transform(frames.orthonormalise(R), t))
