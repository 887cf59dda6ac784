"""Human skeletons, the sphere body model, and the data files (paper -fmt predictions, UOLA recordings and scenes).

The skeleton has 11 joints in the order of ``../shared/data/README.md``. Only the right arm is measured or
predicted; the other seven joints are rigid offsets from the right shoulder and carry its covariance.
Over 400 lines because the three file formats share the skeleton completion and the UOLA rules that read them.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from casadi_hri.exceptions import ConfigError, DataFileError
from casadi_hri.human.csv_tables import check_covariances, read_table, write_table
from casadi_hri.human.model import UOLA_SKELETON

JOINT_NAMES: tuple[str, ...] = UOLA_SKELETON.points
ARM_JOINT_NAMES: tuple[str, ...] = ("right_shoulder", "right_elbow", "right_wrist", "right_palm")
N_JOINTS = len(JOINT_NAMES)
N_ARM_JOINTS = len(ARM_JOINT_NAMES)

# Rigid completion (data/README.md): each non-arm joint is its parent plus a fixed offset [m].
RIGID_OFFSETS: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("neck", "right_shoulder", (0.2, 0.0, 0.0)),
    ("head", "neck", (0.0, 0.0, 0.15)),
    ("torso", "neck", (0.0, 0.0, -0.6)),
    ("left_shoulder", "neck", (0.2, 0.0, 0.0)),
    ("left_elbow", "left_shoulder", (0.0, 0.0, -0.3)),
    ("left_wrist", "left_elbow", (0.0, 0.0, -0.3)),
    ("left_palm", "left_wrist", (0.0, 0.0, -0.1)),
)

# Sphere body model (PROTOCOL.md), from the preset: segments, spheres per segment.
SEGMENTS: tuple[tuple[str, str], ...] = tuple((a, b) for a, b, _, _ in UOLA_SKELETON.segments)
SPHERES_PER_SEGMENT: tuple[int, ...] = tuple(n for _, _, n, _ in UOLA_SKELETON.segments)


def joint_index(name: str) -> int:
    """Index of a skeleton joint.

    Args:
        name: Joint name, one of :data:`JOINT_NAMES`.

    Returns:
        0-based index into the 11-joint skeleton.

    Raises:
        ConfigError: If the name is unknown; the message lists the valid names.
    """
    if name not in JOINT_NAMES:
        raise ConfigError(f"unknown human joint {name!r}; expected one of {', '.join(JOINT_NAMES)}")
    return JOINT_NAMES.index(name)


def _check_trailing_shape(array: np.ndarray, expected: tuple[int, ...], what: str) -> None:
    if array.shape[len(array.shape) - len(expected) :] != expected or array.ndim < len(expected):
        raise ConfigError(f"{what} has shape {array.shape}; expected (..., {', '.join(map(str, expected))})")


def complete_skeleton(arm: np.ndarray) -> np.ndarray:
    """Complete the 11-joint skeleton from the right arm with the rigid offsets of data/README.md.

    Args:
        arm: Right-arm joint positions [m], shape (..., 4, 3), in :data:`ARM_JOINT_NAMES` order.

    Returns:
        Full skeleton [m], shape (..., 11, 3), in :data:`JOINT_NAMES` order.
    """
    arm = np.asarray(arm, dtype=float)
    _check_trailing_shape(arm, (N_ARM_JOINTS, 3), "arm joints")
    joints = np.zeros((*arm.shape[:-2], N_JOINTS, 3))
    joints[..., :N_ARM_JOINTS, :] = arm
    for name, parent, offset in RIGID_OFFSETS:
        joints[..., joint_index(name), :] = joints[..., joint_index(parent), :] + np.asarray(offset)
    return joints


def complete_covariances(arm_covs: np.ndarray) -> np.ndarray:
    """Complete per-joint covariances: the seven non-arm joints carry the right shoulder's covariance.

    Args:
        arm_covs: Right-arm joint covariances [m^2], shape (..., 4, 3, 3).

    Returns:
        Covariances [m^2], shape (..., 11, 3, 3).
    """
    arm_covs = np.asarray(arm_covs, dtype=float)
    _check_trailing_shape(arm_covs, (N_ARM_JOINTS, 3, 3), "arm covariances")
    covs = np.zeros((*arm_covs.shape[:-3], N_JOINTS, 3, 3))
    covs[..., :N_ARM_JOINTS, :, :] = arm_covs
    shoulder = arm_covs[..., joint_index("right_shoulder"), :, :]
    for name, _, _ in RIGID_OFFSETS:
        covs[..., joint_index(name), :, :] = shoulder
    return covs


def human_spheres(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The PROTOCOL.md sphere body model of 11-joint skeletons (..., 11, 3) [m]: centres (..., 170, 3), radii (170,)."""
    return UOLA_SKELETON.spheres(joints)


# ----------------------------------------------------------------------------------------------------
# Data files (../shared/data/README.md)
# ----------------------------------------------------------------------------------------------------

UOLA_ROW_PERIOD = 0.01  # [s] between rows of a UOLA recording (100 Hz)
UOLA_PREDICTION_PERIOD = 0.1  # [s] between rows of a stored UOLA prediction
FMT_KNOT_PERIOD = 0.25  # [s] between rows of a paper -fmt prediction
DEFAULT_STATION: tuple[float, float, float] = (
    0.19,
    0.72,
    1.48,
)  # [m] first-frame right shoulder (PROTOCOL.md)
DEFAULT_OBSERVED_ROWS = 100
UOLA_SPLITS: tuple[str, ...] = ("dev", "train")
_DIMENSIONS = 3
_COV_SIZE = _DIMENSIONS * _DIMENSIONS
_FMT_HEADER = ",".join(f"{name}{axis}" for name in JOINT_NAMES for axis in "xyz")


@dataclass(frozen=True, eq=False)
class HumanMotion:
    """A recorded or synthetic human motion.

    Attributes:
        times: Sample times [s], shape (T,), increasing.
        joints: Full skeleton [m], shape (T, 11, 3), in the robot base frame.
    """

    times: np.ndarray
    joints: np.ndarray

    def __post_init__(self) -> None:
        if self.times.ndim != 1 or self.joints.shape != (len(self.times), N_JOINTS, _DIMENSIONS):
            raise ConfigError(
                f"HumanMotion: times shape {self.times.shape} and joints shape {self.joints.shape}; "
                f"expected (T,) and (T, {N_JOINTS}, 3)"
            )


@dataclass(frozen=True, eq=False)
class StoredPrediction:
    """A stored prediction of the full skeleton.

    Attributes:
        times: Absolute times of the rows [s], shape (K,), increasing.
        means: Predicted joint means [m], shape (K, 11, 3).
        covs: Joint covariances [m^2], shape (K, 11, 3, 3), symmetric positive definite.
    """

    times: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    def __post_init__(self) -> None:
        rows = len(self.times)
        if (
            self.times.ndim != 1
            or self.means.shape != (rows, N_JOINTS, _DIMENSIONS)
            or self.covs.shape != (rows, N_JOINTS, _DIMENSIONS, _DIMENSIONS)
        ):
            raise ConfigError(
                f"StoredPrediction: shapes times {self.times.shape}, means {self.means.shape}, covs "
                f"{self.covs.shape}; expected (K,), (K, {N_JOINTS}, 3), (K, {N_JOINTS}, 3, 3)"
            )


@dataclass(frozen=True, eq=False)
class UolaScene:
    """One UOLA dev scenario placed in the robot base frame.

    Time base: row i of the recording is at ``i * 0.01`` s. The observation is the first ``observed_rows``
    rows, so ``observed_until`` is the time of the last observed row (0.99 s for 100 rows). The stored UOLA
    prediction starts at that instant: its row 0 equals the last observed frame (checked to 1e-4 m on scenes
    120, 281, 303, 999), and its row k is at ``observed_until + 0.1 k``.

    Attributes:
        scene: Scenario id (the N of ``traj_N.csv``).
        motion: Ground truth, translated so that the first-frame right shoulder is at the station, skeleton
            completed.
        observed_until: Time of the last observed row [s].
        prediction: The stored UOLA prediction, translated the same way, or None when the stored files are
            unusable (see ``prediction_issue``).
        prediction_issue: Why ``prediction`` is None ("" when it is not).
    """

    scene: int
    motion: HumanMotion
    observed_until: float
    prediction: StoredPrediction | None
    prediction_issue: str


def read_fmt_prediction(means_csv: Path, vars_csv: Path, dt: float = FMT_KNOT_PERIOD) -> StoredPrediction:
    """Read a paper ``-fmt`` pair (``{N}-means-fmt.csv``, ``{N}-vars-fmt.csv``).

    Args:
        means_csv: Means file: 1 header row, then rows of 33 numbers (11 joints x xyz) [m].
        vars_csv: Covariance file: no header, rows of 99 numbers (11 row-major 3x3 matrices) [m^2].
        dt: Time between rows [s]; row k is at ``k * dt``.

    Returns:
        The prediction.

    Raises:
        DataFileError: Malformed file, or the two files have different row counts.
        CovarianceError: A covariance that is not symmetric positive definite.
    """
    means = read_table(means_csv, N_JOINTS * _DIMENSIONS, JOINT_NAMES, _DIMENSIONS, header=True)
    covs = read_table(vars_csv, N_JOINTS * _COV_SIZE, JOINT_NAMES, _COV_SIZE)
    if len(means) != len(covs):
        raise DataFileError(f"{vars_csv}: {len(covs)} rows; expected {len(means)}, as in {means_csv}")
    covs = covs.reshape(-1, N_JOINTS, _DIMENSIONS, _DIMENSIONS)
    check_covariances(covs, Path(vars_csv), 1, JOINT_NAMES)
    times = np.arange(len(means)) * dt
    return StoredPrediction(times=times, means=means.reshape(-1, N_JOINTS, _DIMENSIONS), covs=covs)


def write_fmt_prediction(prediction: StoredPrediction, means_csv: Path, vars_csv: Path) -> None:
    """Write a prediction as a paper ``-fmt`` pair (times are not stored; rows are knots)."""
    rows = len(prediction.times)
    write_table(means_csv, prediction.means.reshape(rows, -1), header=_FMT_HEADER)
    write_table(vars_csv, prediction.covs.reshape(rows, -1))


MOCAP_JUMP = 0.5  # [m] in one row: larger steps of an arm joint are motion-capture errors (marker swaps)


def recorded_rows(arm: np.ndarray) -> int:
    """Rows of real recording in a UOLA arm motion (T, 4, 3): up to the last change; the rest repeats it (padding).

    A frozen recording (no row ever changes) has 0 rows of real motion.
    """
    moving = np.flatnonzero(np.any(np.diff(arm.reshape(len(arm), -1), axis=0) != 0, axis=1))
    return int(moving[-1] + 2) if moving.size else 0


def jump_rows(arm: np.ndarray) -> np.ndarray:
    """Indices of the rows of an arm motion (T, 4, 3) that end a step larger than :data:`MOCAP_JUMP`."""
    steps = np.linalg.norm(np.diff(arm, axis=0), axis=-1).max(axis=1)
    return np.flatnonzero(steps > MOCAP_JUMP) + 1


def future_truth_issue(scene: UolaScene, needed: float) -> str:
    """Why the scene's recorded motion after the observation cannot serve as ground truth ("" when it can): a frozen
    recording, motion that stops less than ``needed`` [s] after the observation, or a motion-capture jump in it."""
    arm = scene.motion.joints[:, : len(ARM_JOINT_NAMES)]
    rows = recorded_rows(arm)
    if rows == 0:
        return "frozen recording (one repeated row)"
    future = float(scene.motion.times[rows - 1]) - scene.observed_until
    if future < needed:
        return f"the recorded motion stops {future:.2f} s after the observation (< {needed} s; the rest is padding)"
    first = int(np.searchsorted(scene.motion.times, scene.observed_until, side="right"))
    if np.any(jump_rows(arm[:rows]) >= first):
        return f"motion-capture jump > {MOCAP_JUMP} m in one row after the observation"
    return ""


def read_uola_recording(path: Path) -> np.ndarray:
    """Read a UOLA recording (``traj_N.csv``): rows of 12 numbers, x,y,z of the 4 right-arm joints.

    Returns:
        Arm joint positions [m], shape (T, 4, 3), in the motion-capture frame.

    Raises:
        DataFileError: Missing, empty or malformed file.
    """
    table = read_table(path, N_ARM_JOINTS * _DIMENSIONS, ARM_JOINT_NAMES, _DIMENSIONS)
    return table.reshape(-1, N_ARM_JOINTS, _DIMENSIONS)


def write_uola_recording(path: Path, arm: np.ndarray) -> None:
    """Write arm joint positions [m], shape (T, 4, 3), as a UOLA recording."""
    write_table(path, np.asarray(arm, dtype=float).reshape(len(arm), -1))


def read_uola_prediction(pred_csv: Path, predvar_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a stored UOLA prediction (``pred_N.csv`` and ``predvar_N.csv``).

    Args:
        pred_csv: Rows of 12 numbers, the predicted arm joints [m].
        predvar_csv: Rows of 144 numbers, a 12x12 row-major covariance [m^2] over the 12 coordinates.

    Returns:
        Means [m], shape (K, 4, 3), and the 3x3 diagonal blocks of the covariances [m^2], shape (K, 4, 3, 3).

    Raises:
        DataFileError: Malformed file, or the two files have different row counts.
        CovarianceError: A diagonal block that is not symmetric positive definite.
    """
    means = read_table(pred_csv, N_ARM_JOINTS * _DIMENSIONS, ARM_JOINT_NAMES, _DIMENSIONS)
    size = N_ARM_JOINTS * _DIMENSIONS
    full = read_table(predvar_csv, size * size, [f"coordinate {i + 1}" for i in range(size)], size)
    if len(means) != len(full):
        raise DataFileError(f"{predvar_csv}: {len(full)} rows; expected {len(means)}, as in {pred_csv}")
    full = full.reshape(-1, N_ARM_JOINTS, _DIMENSIONS, N_ARM_JOINTS, _DIMENSIONS)
    joint = np.arange(N_ARM_JOINTS)
    blocks = full[:, joint, :, joint, :].transpose(1, 0, 2, 3)
    check_covariances(blocks, Path(predvar_csv), 1, ARM_JOINT_NAMES)
    return means.reshape(-1, N_ARM_JOINTS, _DIMENSIONS), blocks


def write_uola_prediction(pred_csv: Path, predvar_csv: Path, means: np.ndarray, covs: np.ndarray) -> None:
    """Write arm means [m] (K, 4, 3) and per-joint covariances [m^2] (K, 4, 3, 3) as a UOLA prediction.

    The 12x12 covariance is block diagonal (cross-joint terms are zero), which is what the reader keeps.
    """
    rows = len(means)
    size = N_ARM_JOINTS * _DIMENSIONS
    full = np.zeros((rows, size, size))
    for joint in range(N_ARM_JOINTS):
        block = slice(joint * _DIMENSIONS, (joint + 1) * _DIMENSIONS)
        full[:, block, block] = covs[:, joint]
    write_table(pred_csv, np.asarray(means, dtype=float).reshape(rows, -1))
    write_table(predvar_csv, full.reshape(rows, -1))


def _recordings(data_dir: Path, split: str) -> tuple[tuple[int, Path], ...]:
    """(N, path) of every ``uola/<split>/traj_N.csv``, sorted by N.

    Raises:
        DataFileError: If the folder holds no recording.
    """
    folder = Path(data_dir) / "uola" / split
    found = sorted(
        (int(match.group(1)), p)
        for p in folder.glob("traj_*.csv")
        if (match := re.fullmatch(r"traj_([0-9]+)\.csv", p.name))
    )
    if not found:
        raise DataFileError(f"{folder}: no traj_N.csv recordings; expected the UOLA {split} folder")
    return tuple(found)


def uola_dev_scenes(data_dir: Path) -> tuple[int, ...]:
    """Ids of the UOLA dev scenarios (the N of ``uola/dev/traj_N.csv``), sorted.

    Raises:
        DataFileError: If the folder holds no recording.
    """
    return tuple(number for number, _ in _recordings(data_dir, "dev"))


def uola_train_files(data_dir: Path) -> tuple[Path, ...]:
    """The UOLA training recordings (``uola/train/traj_N.csv``), sorted by N.

    Raises:
        DataFileError: If the folder holds no recording.
    """
    return tuple(path for _, path in _recordings(data_dir, "train"))


def uola_train_scenes(data_dir: Path) -> tuple[int, ...]:
    """Ids of the UOLA training recordings (the N of ``uola/train/traj_N.csv``), sorted.

    Raises:
        DataFileError: If the folder holds no recording.
    """
    return tuple(int(re.fullmatch(r"traj_(\d+)\.csv", p.name).group(1)) for p in uola_train_files(data_dir))


def load_uola_scene(
    data_dir: Path,
    scene: int,
    station: tuple[float, float, float] = DEFAULT_STATION,
    observed_rows: int = DEFAULT_OBSERVED_ROWS,
    split: str = "dev",
) -> UolaScene:
    """Load one UOLA scenario, placed so that its first-frame right shoulder is at ``station``.

    Args:
        data_dir: The shared data folder.
        scene: Scenario id, one of :func:`uola_dev_scenes` (or, with ``split`` "train", :func:`uola_train_scenes`).
        station: Position of the first-frame right shoulder in the robot base frame [m].
        observed_rows: Number of observed rows before the prediction starts. A recording with fewer rows is
            all observation (no future ground truth; scenes 3000 and 3001 have 61 rows).
        split: "dev", or "train" (a training recording used as a scene: it has no stored prediction).

    Returns:
        The scene (see :class:`UolaScene` for the time base).

    Raises:
        DataFileError: Unknown scene or malformed recording.
        ConfigError: ``observed_rows`` < 1.
    """
    if split not in UOLA_SPLITS:
        raise ConfigError(f"UOLA split {split!r}; expected one of {UOLA_SPLITS}")
    folder = Path(data_dir) / "uola" / split
    traj = folder / f"traj_{scene}.csv"
    if not os.path.isfile(traj):
        known = uola_dev_scenes(data_dir) if split == "dev" else uola_train_scenes(data_dir)
        raise DataFileError(f"unknown UOLA {split} scene {scene}; expected one of {known}")
    arm = read_uola_recording(traj)
    if observed_rows < 1:
        raise ConfigError(f"observed_rows {observed_rows}; expected >= 1")
    offset = np.asarray(station, dtype=float) - arm[0, joint_index("right_shoulder")]
    times = np.arange(len(arm)) * UOLA_ROW_PERIOD
    motion = HumanMotion(times=times, joints=complete_skeleton(arm + offset))
    observed_until = float(times[min(observed_rows, len(arm)) - 1])
    if split == "train":
        return UolaScene(scene, motion, observed_until, None, "a training recording has no stored prediction")
    try:
        means, covs = read_uola_prediction(folder / f"pred_{scene}.csv", folder / f"predvar_{scene}.csv")
    except DataFileError as error:
        return UolaScene(scene, motion, observed_until, None, str(error))
    prediction = StoredPrediction(
        times=observed_until + np.arange(len(means)) * UOLA_PREDICTION_PERIOD,
        means=complete_skeleton(means + offset),
        covs=complete_covariances(covs),
    )
    return UolaScene(scene, motion, observed_until, prediction, "")
