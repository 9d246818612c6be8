"""The one policy file format of the stack (``*.policy.safetensors``), for every policy kind.

Layout: a single safetensors file. The tensors are the policy's arrays (float64); the safetensors
metadata holds one entry, ``hopper_policy``, a JSON header:

```
{
  "format": "hopper_policy", "format_version": 1,
  "kind": "feedback_net" | "torque_net" | "tvlg" | "pd_hop",
  "state_fields": STATE_FIELDS, "action_fields": ACTION_FIELDS,
  "robot": "sim" | "real", "torque_limit": <N m>,
  "parameters": {...},      # kind-specific, see below
  "tensors": {name: {"shape": [...], "dtype": "float64", "sha256": <hex of the raw bytes>}},
  "provenance": {"config": {...}, "training_bags": [{"path", "sha256"}], "git_revision",
                 "git_dirty", "created_utc", ...}
}
```

Kinds and their tensors/parameters:

- ``feedback_net`` / ``torque_net``: ``input_mean`` (7,), ``input_std`` (7,) (the input
  normalization is part of the model), ``layers.{i}.weight`` (out, in), ``layers.{i}.bias``;
  parameters ``{"activation": "elu", "layer_sizes": [7, 10, 10, 10, 23 or 2]}``. The feedback
  net's 23 outputs are ``k[2], K[2x7] row-major, x_hat[7]`` (``output_layout`` in parameters).
- ``tvlg``: ``k`` (T, 2), ``K`` (T, 2, 7), ``x_hat`` (T, 7), ``sigma`` (T, 2, 2);
  parameters ``{"horizon": T, "dt": 0.01, "beyond_horizon": "hold_last" | "zero_torque"}``.
- ``pd_hop``: no tensors; parameters are :class:`~hopper_common.policy.pd_hop.PdHopParameters`.

A second metadata entry, ``hopper_policy_sha256``, is the sha256 of the header's JSON text: the
tensors are covered by their own sha256s, and this covers the header, so a flipped bit anywhere
in the file is refused rather than read as another torque limit or gain. (Files written before
it have no digest and are read as before; any other metadata key is refused, so a damaged key
cannot pass as such a file.)

The header sits inside the weights file so the two can never be separated or mismatched, and
safetensors loads without running code (never pickle). :func:`load_policy` checks every field,
every shape against the header and the architecture, every tensor's sha256 and finiteness, then
runs the policy on the robot's nominal states (:func:`nominal_output_problem`: finite weights can
still give non-finite or absurd torques), and raises :class:`PolicyFileError` naming the file and
exactly what differs.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ..robot import PARAMETER_SETS, robot_parameters
from ..state import ACTION_DIM, ACTION_FIELDS, CONTACT, INITIAL_STATES, REST_INDEX, STATE_DIM, STATE_FIELDS
from .base import ACTIVATIONS, FEEDBACK_OUTPUT_DIM, Policy, PolicyError
from .kinds import POLICY_CLASSES
from .networks import FeedbackNetPolicy, TorqueNetPolicy
from .pd_hop import PdHopParameters, PdHopPolicy
from .tvlg import BEYOND_HORIZON, TvlgPolicy

FORMAT_NAME = "hopper_policy"
FORMAT_VERSION = 1
HEADER_KEY = "hopper_policy"
HEADER_DIGEST_KEY = "hopper_policy_sha256"
SUFFIX = ".policy.safetensors"

FEEDBACK_OUTPUT_LAYOUT: dict[str, Any] = {
    "k": [0, ACTION_DIM],
    "K": [ACTION_DIM, ACTION_DIM + ACTION_DIM * STATE_DIM],
    "x_hat": [ACTION_DIM + ACTION_DIM * STATE_DIM, FEEDBACK_OUTPUT_DIM],
    "K_order": "row-major (action, state)",
}
_DTYPES = {"float64": np.float64, "float32": np.float32}
_REQUIRED_HEADER = ("format", "format_version", "kind", "state_fields", "action_fields", "robot",
                    "torque_limit", "parameters", "tensors", "provenance")


class PolicyFileError(ValueError):
    """A policy file that is unreadable, corrupted, truncated or does not match its header."""


@dataclass(frozen=True)
class PolicyFile:
    """A validated policy file: the header and the tensors (float64)."""

    path: Path | None
    header: dict[str, Any]
    tensors: dict[str, np.ndarray]

    @property
    def kind(self) -> str:
        return str(self.header["kind"])

    @property
    def provenance(self) -> dict[str, Any]:
        return dict(self.header["provenance"])


# --------------------------------------------------------------------------------------------
# Provenance
# --------------------------------------------------------------------------------------------


def bag_sha256(path: str | os.PathLike[str]) -> str:
    """sha256 of a bag's recorded data: its .mcap file(s) (names and bytes, in name order).

    metadata.yaml is left out: it is derived from the MCAP and rewritten by tools.
    """
    p = Path(path)
    files = [p] if p.is_file() else sorted(p.glob("*.mcap"))
    if not files:
        raise PolicyFileError(f"{p}: no .mcap file to hash")
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.name.encode())
        with f.open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def git_revision(repo: str | os.PathLike[str] | None = None) -> tuple[str | None, bool | None]:
    """(HEAD commit, working tree dirty) of ``repo`` (default: this file's checkout), or Nones."""
    where = str(repo) if repo is not None else str(Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(["git", "-C", where, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", where, "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=True).stdout
        return rev, bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def make_provenance(
    config: Mapping[str, Any] | None = None,
    training_bags: Iterable[str | os.PathLike[str]] = (),
    *,
    repo: str | os.PathLike[str] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """Where a policy came from: its config, the sha256 of each training bag, the git revision."""
    rev, dirty = git_revision(repo)
    prov: dict[str, Any] = {
        "config": dict(config or {}),
        "training_bags": [{"path": str(b), "sha256": bag_sha256(b)} for b in training_bags],
        "git_revision": rev,
        "git_dirty": dirty,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    prov.update(extra)
    json.dumps(prov)  # fail here, not at save time, on non-JSON values
    return prov


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _tensor_sha256(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def policy_header(policy: Policy, provenance: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON header :func:`save_policy` writes for ``policy``."""
    params = dict(policy.parameters())
    if isinstance(policy, FeedbackNetPolicy):
        params["output_layout"] = dict(FEEDBACK_OUTPUT_LAYOUT)
    tensors = {name: np.ascontiguousarray(a, dtype=np.float64) for name, a in policy.tensors().items()}
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "kind": policy.kind,
        "state_fields": list(STATE_FIELDS),
        "action_fields": list(ACTION_FIELDS),
        "robot": policy.robot,
        "torque_limit": policy.torque_limit,
        "parameters": params,
        "tensors": {name: {"shape": list(a.shape), "dtype": "float64", "sha256": _tensor_sha256(a)}
                    for name, a in tensors.items()},
        "provenance": dict(provenance or {}),
    }


def save_policy(
    path: str | os.PathLike[str],
    policy: Policy,
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``policy`` to ``path`` (atomically: a reader never sees a half-written file)."""
    from safetensors.numpy import save_file

    path = Path(path)
    header = policy_header(policy, provenance)
    try:
        text = json.dumps(header, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{path}: header is not JSON-serializable (provenance?): {exc}") from exc
    tensors = {name: np.ascontiguousarray(a, dtype=np.float64) for name, a in policy.tensors().items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    digest = hashlib.sha256(text.encode()).hexdigest()
    save_file(tensors, str(tmp), metadata={HEADER_KEY: text, HEADER_DIGEST_KEY: digest})
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------------------------
# Reading and validation
# --------------------------------------------------------------------------------------------


def _expected_tensor_shapes(header: Mapping[str, Any], problems: list[str]) -> dict[str, tuple[int, ...]]:
    """The tensors the header's kind and parameters imply (problems appended when unusable)."""
    kind, params = header["kind"], header["parameters"]
    if kind in ("feedback_net", "torque_net"):
        sizes = params.get("layer_sizes")
        if params.get("activation") not in ACTIVATIONS:
            problems.append(f"activation {params.get('activation')!r} is not one of {ACTIVATIONS}")
        if (not isinstance(sizes, list) or len(sizes) < 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in sizes)):
            problems.append(f"parameters.layer_sizes {sizes!r} is not a list of >= 2 positive ints")
            return {}
        out_dim = FEEDBACK_OUTPUT_DIM if kind == "feedback_net" else ACTION_DIM
        if kind == "feedback_net" and params.get("output_layout") != FEEDBACK_OUTPUT_LAYOUT:
            problems.append(f"output_layout {params.get('output_layout')} differs from this stack's {FEEDBACK_OUTPUT_LAYOUT}")
        if sizes[0] != STATE_DIM:
            problems.append(f"layer_sizes starts with {sizes[0]} inputs, the state has {STATE_DIM}")
        if sizes[-1] != out_dim:
            problems.append(f"layer_sizes ends with {sizes[-1]} outputs, a {kind} has {out_dim}")
        shapes = {"input_mean": (STATE_DIM,), "input_std": (STATE_DIM,)}
        for i in range(len(sizes) - 1):
            shapes[f"layers.{i}.weight"] = (sizes[i + 1], sizes[i])
            shapes[f"layers.{i}.bias"] = (sizes[i + 1],)
        return shapes
    if kind == "tvlg":
        T = params.get("horizon")
        if not isinstance(T, int) or isinstance(T, bool) or T < 1:
            problems.append(f"parameters.horizon {T!r} is not a positive int")
            return {}
        if params.get("beyond_horizon") not in BEYOND_HORIZON:
            problems.append(f"parameters.beyond_horizon {params.get('beyond_horizon')!r} is not one of {BEYOND_HORIZON}")
        dt = params.get("dt")
        if not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
            problems.append(f"parameters.dt {dt!r} is not a positive number")
        return {"k": (T, ACTION_DIM), "K": (T, ACTION_DIM, STATE_DIM), "x_hat": (T, STATE_DIM),
                "sigma": (T, ACTION_DIM, ACTION_DIM)}
    return {}  # pd_hop


def _describe(name: str) -> str:
    """'layers.2.weight' -> 'layer 2 weight' (how people say it)."""
    parts = name.split(".")
    if len(parts) == 3 and parts[0] == "layers":
        return f"layer {parts[1]} {parts[2]}"
    return name


def _header_type_problem(header: Any) -> str | None:
    """The first structural problem of a header (a missing key, a field of the wrong JSON type), if any."""
    if not isinstance(header, dict):
        return "header is not a JSON object"
    missing = [k for k in _REQUIRED_HEADER if k not in header]
    if missing:
        return f"header lacks {missing}"
    for key in ("state_fields", "action_fields"):
        if not isinstance(header[key], list):
            return f"{key} is not a list"
    for key in ("parameters", "tensors", "provenance"):
        if not isinstance(header[key], dict):
            return f"{key} is not a JSON object"
    for key in ("format", "kind", "robot"):
        if not isinstance(header[key], str):
            return f"{key} {header[key]!r} is not a string"
    return None


def _validate_header(header: Any) -> list[str]:
    structural = _header_type_problem(header)
    if structural is not None:
        return [structural]
    problems: list[str] = []
    if header["format"] != FORMAT_NAME:
        problems.append(f"format is {header['format']!r}, expected {FORMAT_NAME!r}")
    version = header["format_version"]
    if version != FORMAT_VERSION:
        newer = isinstance(version, int) and version > FORMAT_VERSION
        problems.append(f"format_version {version!r} is not supported (this stack reads {FORMAT_VERSION}"
                        f"{'; the file was written by a newer version' if newer else ''})")
    if header["kind"] not in POLICY_CLASSES:
        problems.append(f"kind {header['kind']!r} is not one of {sorted(POLICY_CLASSES)}")
    if list(header["state_fields"]) != list(STATE_FIELDS):
        problems.append(f"state_fields {header['state_fields']} differ from this stack's {list(STATE_FIELDS)}")
    if list(header["action_fields"]) != list(ACTION_FIELDS):
        problems.append(f"action_fields {header['action_fields']} differ from this stack's {list(ACTION_FIELDS)}")
    robot = header["robot"]
    if robot not in PARAMETER_SETS:
        problems.append(f"robot {robot!r} is not one of {sorted(PARAMETER_SETS)}")
    else:
        limit = header["torque_limit"]
        max_torque = PARAMETER_SETS[robot].max_torque
        if not isinstance(limit, (int, float)) or not (math.isfinite(limit) and 0 < limit <= max_torque):
            problems.append(f"torque_limit {limit!r} is not in (0, {max_torque}] (robot {robot!r})")
    return problems


def _read_safetensors(path: Path) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """The metadata and the tensors of a safetensors file."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="np") as f:
            metadata = f.metadata() or {}
            names = list(f.keys())
            tensors = {name: f.get_tensor(name) for name in names}
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyFileError(f"{path}: not a readable safetensors file (truncated or corrupted?): {exc}") from exc
    return metadata, tensors


def _header_from_metadata(path: Path, metadata: Mapping[str, str]) -> Any:
    """The JSON header of a policy file's metadata, its sha256 checked."""
    if HEADER_KEY not in metadata:
        raise PolicyFileError(f"{path}: safetensors metadata has no {HEADER_KEY!r} header (not a hopper policy file)")
    unknown = sorted(set(metadata) - {HEADER_KEY, HEADER_DIGEST_KEY})
    if unknown:
        raise PolicyFileError(f"{path}: safetensors metadata has unknown entries {unknown} (damaged?)")
    digest = metadata.get(HEADER_DIGEST_KEY)
    if digest is not None and hashlib.sha256(metadata[HEADER_KEY].encode()).hexdigest() != digest:
        raise PolicyFileError(f"{path}: the {HEADER_KEY!r} header does not match its sha256 (corrupted header)")
    try:
        return json.loads(metadata[HEADER_KEY])
    except json.JSONDecodeError as exc:
        raise PolicyFileError(f"{path}: the {HEADER_KEY!r} header is not valid JSON: {exc}") from exc


def _tensor_set_problems(kind: str, declared: Mapping[str, Any], tensors: Mapping[str, np.ndarray],
                         expected: Mapping[str, tuple[int, ...]]) -> list[str]:
    """Tensors missing from or extra to the file, the header or the kind."""
    problems = [f"tensor {name!r} is in the header but not in the file" for name in sorted(set(declared) - set(tensors))]
    problems += [f"tensor {name!r} is in the file but not in the header" for name in sorted(set(tensors) - set(declared))]
    problems += [f"a {kind} needs tensor {name!r}, the header has none" for name in sorted(set(expected) - set(declared))]
    problems += [f"tensor {name!r} does not belong to a {kind} with these parameters"
                 for name in sorted(set(declared) - set(expected))]
    return problems


def _tensor_problems(name: str, spec: Any, arr: np.ndarray, kind: str, expected: tuple[int, ...] | None) -> list[str]:
    """What is wrong with one tensor against its header entry: shape, dtype, sha256, finiteness."""
    if not isinstance(spec, dict) or not {"shape", "dtype", "sha256"} <= set(spec):
        return [f"header entry of tensor {name!r} lacks shape/dtype/sha256"]
    if (not isinstance(spec["shape"], list) or not all(type(n) is int for n in spec["shape"])
            or not isinstance(spec["dtype"], str) or not isinstance(spec["sha256"], str)):
        return [f"header entry of tensor {name!r} is malformed: {spec}"]
    problems = []
    what, header_shape = _describe(name), tuple(spec["shape"])
    if arr.shape != header_shape:
        problems.append(f"{what} has shape {arr.shape}, header says {header_shape}")
    elif expected is not None and header_shape != expected:
        basis = "the horizon implies" if kind == "tvlg" else "the layer sizes imply"
        problems.append(f"{what} has shape {header_shape}, {basis} {expected}")
    if spec["dtype"] not in _DTYPES or arr.dtype != _DTYPES[spec["dtype"]]:
        problems.append(f"{what} has dtype {arr.dtype}, header says {spec['dtype']}")
    elif _tensor_sha256(arr) != spec["sha256"]:
        problems.append(f"{what} does not match its sha256 (corrupted data)")
    elif not np.all(np.isfinite(arr)):
        problems.append(f"{what} has non-finite values")
    return problems


def read_policy_file(path: str | os.PathLike[str]) -> PolicyFile:
    """Read and validate a policy file (header, tensor set, shapes, sha256, finiteness)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: no such policy file")

    def fail(problems: list[str]) -> PolicyFileError:
        return PolicyFileError(f"{path}: " + "; ".join(problems))

    metadata, tensors = _read_safetensors(path)
    header = _header_from_metadata(path, metadata)
    problems = _validate_header(header)
    if problems:
        raise fail(problems)
    declared, kind = header["tensors"], header["kind"]
    expected = _expected_tensor_shapes(header, problems)
    problems += _tensor_set_problems(kind, declared, tensors, expected)
    for name in sorted(set(declared) & set(tensors)):
        problems += _tensor_problems(name, declared[name], tensors[name], kind, expected.get(name))
    if problems:
        raise fail(problems)
    return PolicyFile(path, header, {name: np.asarray(a, dtype=np.float64) for name, a in tensors.items()})


# A policy's raw torque (before its clamp) on a nominal state beyond this multiple of the robot's limit
# is no policy but a broken file (e.g. weights scaled by 1e100): clamping would hide it as a bang-bang.
# The bundled trained nets reach 1.1x (sim) and 5.5x (real); untrained ones with weights of an
# initialiser's scale stay far below too (a factor 1e4 is 6.75 kN m on the real robot's 0.675 N m).
SANE_TORQUE_FACTOR = 1e4


def _nominal_states() -> tuple[np.ndarray, list[str]]:
    """The robot's nominal states: the initial states, in the air and with the foot in contact."""
    names = {1: "x0^1", 2: "x0^2", REST_INDEX: "standing at rest"}
    air = np.array([INITIAL_STATES[i] for i in names])
    ground = air.copy()
    ground[:, CONTACT] = 1.0
    labels = [f"{n} in the air" for n in names.values()] + [f"{n} in contact" for n in names.values()]
    return np.vstack([air, ground]), labels


def _raw_outputs(policy: Policy, states: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, list[str] | None]:
    """The policy's terms on ``states`` and its torque before the clamp; tvlg: over its horizon at x_hat."""
    if isinstance(policy, TvlgPolicy):
        return {"k": policy.k, "K": policy.K, "x_hat": policy.x_hat}, policy.k, None
    if isinstance(policy, FeedbackNetPolicy):
        y = policy.forward(states)
        layout = FEEDBACK_OUTPUT_LAYOUT
        k, K = y[:, slice(*layout["k"])], y[:, slice(*layout["K"])].reshape(-1, ACTION_DIM, STATE_DIM)
        x_hat = y[:, slice(*layout["x_hat"])]
        return {"k": k, "K": K, "x_hat": x_hat}, k + np.einsum("nij,nj->ni", K, states - x_hat), []
    if isinstance(policy, TorqueNetPolicy):
        u = policy.forward(states)
        return {"u": u}, u, []
    terms = policy.outputs(states)
    return {"k": terms.k, "K": terms.K, "x_hat": terms.x_desired}, terms.u, []


def nominal_output_problem(policy: Policy) -> str | None:
    """Why ``policy`` must not run, judged on the robot's nominal states, or None: an output that is
    non-finite, or a torque beyond ``SANE_TORQUE_FACTOR`` x the robot's limit (before the clamp)."""
    states, labels = _nominal_states()
    with np.errstate(all="ignore"):  # overflow is what is being looked for
        terms, u, per_state = _raw_outputs(policy, states)
        bad = [name for name, a in terms.items() if not np.all(np.isfinite(a))]
        if not np.all(np.isfinite(u)):
            bad.append("torque")
    where = "over its horizon" if per_state is None else "on the nominal states"
    if bad:
        if per_state is not None:
            rows = ~np.all(np.isfinite(np.hstack([a.reshape(len(states), -1) for a in [*terms.values(), u]])), axis=1)
            where = "on the nominal state(s) " + ", ".join(label for label, r in zip(labels, rows) if r)
        return f"its {', '.join(bad)} output(s) are non-finite {where}"
    limit = robot_parameters(policy.robot).max_torque
    worst = float(np.max(np.abs(u)))
    if worst > SANE_TORQUE_FACTOR * limit:
        if per_state is not None:
            where = "on the nominal state " + labels[int(np.argmax(np.max(np.abs(u), axis=1)))]
        return (f"its torque reaches {worst:.3g} N m {where}, beyond any sane torque "
                f"({SANE_TORQUE_FACTOR:g} x the {limit:g} N m limit of robot {policy.robot!r})")
    return None


def policy_from_file(pf: PolicyFile) -> Policy:
    """Build the numpy policy a validated :class:`PolicyFile` describes."""
    h, t, params = pf.header, pf.tensors, pf.header["parameters"]
    common = {"robot": h["robot"], "torque_limit": float(h["torque_limit"])}
    try:
        policy: Policy
        if h["kind"] in ("feedback_net", "torque_net"):
            n = len(params["layer_sizes"]) - 1
            cls = FeedbackNetPolicy if h["kind"] == "feedback_net" else TorqueNetPolicy
            policy = cls([t[f"layers.{i}.weight"] for i in range(n)], [t[f"layers.{i}.bias"] for i in range(n)],
                         t["input_mean"], t["input_std"], activation=params["activation"], **common)
        elif h["kind"] == "tvlg":
            policy = TvlgPolicy(t["k"], t["K"], t["x_hat"], t["sigma"], dt=float(params["dt"]),
                                beyond_horizon=params["beyond_horizon"], **common)
        else:
            policy = PdHopPolicy(PdHopParameters.from_dict(params), **common)
    except PolicyError as exc:
        raise PolicyFileError(f"{pf.path}: {exc}") from exc
    problem = nominal_output_problem(policy)
    if problem is not None:
        raise PolicyFileError(f"{pf.path}: refused, {problem}")
    policy.name = f"{h['kind']}:{pf.path.name if pf.path else '<memory>'}"
    return policy


def load_policy(path: str | os.PathLike[str]) -> Policy:
    """Load any policy file as a ready-to-run numpy policy (``policy.output(x)``)."""
    return policy_from_file(read_policy_file(path))


__all__ = [
    "FORMAT_VERSION", "HEADER_DIGEST_KEY", "HEADER_KEY", "PolicyFile", "PolicyFileError", "SUFFIX", "bag_sha256",
    "git_revision", "load_policy", "make_provenance", "nominal_output_problem", "policy_from_file", "policy_header",
    "read_policy_file", "save_policy",
]
