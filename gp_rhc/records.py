"""The episode record: what the runner writes per episode, and what audits and figures read.

``played/episode_XXXX.json`` holds, for episode t, everything the lemma audits need and
nothing that depends on unpickling a class: the played pair (pi_t, pibar_t) and the
hallucination policies of the solve that chose them, as parameter records
([`policy_record`][gp_rhc.policies.policy_record]); beta_{t-1} and the weight of that
solve and its diagnostics; the model's size and hyperparameters before the episode's
data; the episode's H transitions; L_pi and L_pibar; and beta_t after the data. The
model of any episode is rebuilt from the records before it.

The format is JSON with a name and a version (`RECORD_FORMAT`, `RECORD_VERSION`);
floats are written in full (Python's shortest round-trip repr), so a record reads back
to the same bits. A reader refuses a record of another format, a newer version, or
another run (its config hash).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import torch

from gp_rhc.integrity import IntegrityError, atomic_write_text

RECORD_FORMAT = "gp-rhc episode record"
RECORD_VERSION = 1


def tensor_record(x: torch.Tensor) -> dict:
    """A tensor as ``{"dtype", "shape", "data"}`` (data flattened, in full precision)."""
    x = x.detach().cpu()
    return {
        "dtype": str(x.dtype).removeprefix("torch."),
        "shape": list(x.shape),
        "data": x.reshape(-1).tolist(),
    }


def tensor_from_record(record: dict) -> torch.Tensor:
    """The tensor of a [`tensor_record`][gp_rhc.records.tensor_record]."""
    dtype = getattr(torch, record["dtype"])
    return torch.tensor(record["data"], dtype=dtype).reshape(record["shape"])


@dataclass
class EpisodeRecord:
    """One episode, as the audits and figures read it.

    Attributes:
        episode: t (1-based).
        config_hash: the run's config hash.
        policy: pi_t, played in episode t.
        adversary: pibar_t.
        hallucination: the planner's etas of the solve that chose the pair (for t = 1
            its initial ones), ``{"line9": {name: eta}, "line10": {...}}`` (names
            ``eta_r``/``eta_u`` or one ``eta``), or None.
        beta: beta_{t-1}, the confidence width of that solve (0 for a mean-model plan).
        weight: lam (or the dual multiplier nu) of that solve.
        n_data: transitions in the model before the episode's data.
        hyperparameters: the model's hyperparameters before the data (name -> tensor),
            or None for a model without them.
        inputs: the episode's model inputs z_h [H, d].
        targets: the episode's targets s_{h+1} - s_h [H, p].
        L_pi: the Lipschitz constant of pi_t.
        L_pibar: that of pibar_t.
        next_beta: beta_t, after the episode's data (the next solve's).
        diagnostics: the planner's numbers of the solve that chose the pair ({} for t = 1).
    """

    episode: int
    config_hash: str
    policy: object
    adversary: object
    hallucination: dict | None
    beta: float
    weight: float
    n_data: int
    hyperparameters: dict | None
    inputs: torch.Tensor
    targets: torch.Tensor
    L_pi: float
    L_pibar: float
    next_beta: float = math.nan
    diagnostics: dict = field(default_factory=dict)

    def eta(self, line: str, g: str):
        """The eta of ``line`` ("line9"/"line10") for J_g (g in "r", "u"); the joint eta
        where the planner has one; None without hallucination policies."""
        if self.hallucination is None:
            return None
        etas = self.hallucination[line]
        return etas.get(f"eta_{g}", etas.get("eta"))

    def etas(self) -> dict:
        """Every eta as ``{"line9.eta_r": eta, ...}`` (empty without any)."""
        return {
            f"{line}.{name}": eta
            for line, etas in (self.hallucination or {}).items()
            for name, eta in etas.items()
        }

    def to_json(self) -> dict:
        """The JSON document of the record (see the module docstring)."""
        from gp_rhc.policies import policy_record

        hallucination = None
        if self.hallucination is not None:
            hallucination = {
                line: {k: policy_record(e) for k, e in etas.items()}
                for line, etas in self.hallucination.items()
            }
        hyper = None
        if self.hyperparameters is not None:
            hyper = {k: tensor_record(v) for k, v in self.hyperparameters.items()}
        return {
            "format": RECORD_FORMAT,
            "version": RECORD_VERSION,
            "episode": self.episode,
            "config_hash": self.config_hash,
            "policy": policy_record(self.policy),
            "adversary": policy_record(self.adversary),
            "hallucination": hallucination,
            "beta": self.beta,
            "weight": self.weight,
            "model": {"n_data": self.n_data, "hyperparameters": hyper},
            "inputs": tensor_record(self.inputs),
            "targets": tensor_record(self.targets),
            "L_pi": self.L_pi,
            "L_pibar": self.L_pibar,
            "next_beta": self.next_beta,
            "diagnostics": self.diagnostics,
        }

    @classmethod
    def from_json(cls, data: dict, where: str = "an episode record") -> EpisodeRecord:
        """Read a record's JSON document.

        Raises:
            IntegrityError: not a record of this format, or of a newer version.
        """
        from gp_rhc.policies import policy_from_record

        if not isinstance(data, dict) or data.get("format") != RECORD_FORMAT:
            raise IntegrityError(f"{where} is not a gp-rhc episode record")
        if data.get("version", math.inf) > RECORD_VERSION:
            raise IntegrityError(
                f"{where} has record version {data.get('version')}, newer than this gp-rhc "
                f"reads ({RECORD_VERSION}); upgrade gp-rhc"
            )
        hallucination = data["hallucination"]
        if hallucination is not None:
            hallucination = {
                line: {k: policy_from_record(e) for k, e in etas.items()}
                for line, etas in hallucination.items()
            }
        hyper = data["model"]["hyperparameters"]
        return cls(
            episode=data["episode"],
            config_hash=data["config_hash"],
            policy=policy_from_record(data["policy"]),
            adversary=policy_from_record(data["adversary"]),
            hallucination=hallucination,
            beta=data["beta"],
            weight=data["weight"],
            n_data=data["model"]["n_data"],
            hyperparameters=None
            if hyper is None
            else {k: tensor_from_record(v) for k, v in hyper.items()},
            inputs=tensor_from_record(data["inputs"]),
            targets=tensor_from_record(data["targets"]),
            L_pi=data["L_pi"],
            L_pibar=data["L_pibar"],
            next_beta=data["next_beta"],
            diagnostics=data["diagnostics"],
        )


def record_path(run_dir: Path, episode: int) -> Path:
    """Where episode ``episode``'s record lives in a run folder."""
    return Path(run_dir) / "played" / f"episode_{episode:04d}.json"


def write_record(run_dir: Path, record: EpisodeRecord) -> Path:
    """Write a record atomically; returns its path."""
    path = record_path(run_dir, record.episode)
    path.parent.mkdir(exist_ok=True)
    atomic_write_text(path, json.dumps(record.to_json()))
    return path


def read_record(run_dir: Path, t: int, config_hash: str) -> EpisodeRecord:
    """Episode ``t``'s record of a run, checked to be of the run ``config_hash`` and of
    its episode.

    Raises:
        FileNotFoundError: the record is missing (the message names it).
        IntegrityError: the record is unreadable, of another run, or of another episode.
    """
    path = record_path(run_dir, t)
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: audit a run made by this version of gp-rhc (runs write "
            "played/episode_XXXX.json), or rerun it"
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise IntegrityError(f"{path} is not readable JSON ({err}); rerun the run") from None
    record = EpisodeRecord.from_json(data, str(path))
    if record.config_hash != config_hash:
        raise IntegrityError(f"{path} belongs to another config than its run folder")
    if record.episode != t:
        raise IntegrityError(f"{path} records episode {record.episode}, not {t}")
    return record


def read_records(run_dir: Path, episodes: int, config_hash: str) -> list[EpisodeRecord]:
    """The records of episodes 1..``episodes`` of a run, each read by
    [`read_record`][gp_rhc.records.read_record] (its checks and errors)."""
    return [read_record(run_dir, t, config_hash) for t in range(1, episodes + 1)]


def warmup_path(run_dir: Path) -> Path:
    """Where a run's warm-up data D_0 lives (``warmup_episodes > 0``)."""
    return Path(run_dir) / "played" / "warmup.json"


def write_warmup(run_dir: Path, inputs: torch.Tensor, targets: torch.Tensor, config_hash: str):
    """Write the warm-up's transitions (inputs [n, d], targets [n, p]) atomically."""
    path = warmup_path(run_dir)
    path.parent.mkdir(exist_ok=True)
    data = {
        "config_hash": config_hash,
        "inputs": tensor_record(inputs),
        "targets": tensor_record(targets),
    }
    atomic_write_text(path, json.dumps(data))
    return path


def read_warmup(
    run_dir: Path, n: int, config_hash: str
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The warm-up's ``n`` transitions of a run: inputs [n, d] and targets [n, p] (None
    when n = 0 and there is no file).

    Raises:
        FileNotFoundError: the run has a warm-up and its file is missing.
        IntegrityError: the file is unreadable, of another run, or not of n transitions.
    """
    path = warmup_path(run_dir)
    if n == 0 and not path.exists():
        return None
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: the run's warm-up data; rerun the run")
    try:
        data = json.loads(path.read_text())
        Z, Y = tensor_from_record(data["inputs"]), tensor_from_record(data["targets"])
    except (OSError, ValueError, KeyError) as err:
        raise IntegrityError(f"{path} is not a readable warm-up ({err}); rerun the run") from None
    if data.get("config_hash") != config_hash:
        raise IntegrityError(f"{path} belongs to another config than its run folder")
    if Z.shape[0] != n or Y.shape[0] != n:
        raise IntegrityError(f"{path} holds {Z.shape[0]} transitions, not the run's {n}")
    return Z, Y


def model_data(
    records: list[EpisodeRecord], warmup: tuple[torch.Tensor, torch.Tensor] | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Every transition of the model, in order: the warm-up's (if any), then the
    records': inputs [n, d] and targets [n, p]."""
    Z = [r.inputs for r in records]
    Y = [r.targets for r in records]
    if warmup is not None:
        Z, Y = [warmup[0], *Z], [warmup[1], *Y]
    return torch.cat(Z), torch.cat(Y)
