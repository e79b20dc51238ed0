"""The paper's baselines (§VI-C): MLP(z̃⁰_i, A, C) and MLP-SEQ(z̃⁰_i, GRU(A), C).

z̃⁰_i = [z⁰_i, t_i, e_i]: the GNN's features plus the variable's keyframe and its entity's
parametrization (robot base pose or object start pose: a one-hot could not generalise to
more objects). A encodes the action sequence token by token — each action is its verb
(one-hot) and, per role (robot, obj, support, giver), the named entity's kind, pose and size
— padded to a fixed length for the MLP, read by a GRU for MLP-SEQ. C is the scene: robots,
objects and tables in fixed, padded slots of [present, pose, size]. Sequences or scenes
longer than the slots are cut (that is the baseline's limitation the paper measures).

They read record.meta["steps", "entities", "entity_params", "actions", "scene"] as the
dataset writes them, and never the constraint graph.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from gnn.batch import Batch, Vocabulary, collate
from gnn.errors import ModelMismatchError
from gnn.model import Standardizer, mlp
from gtsam_fnlp.records import GraphRecord

META_KEYS = ("steps", "entities", "entity_params", "actions", "scene")
ROLES = ("robot", "obj", "support", "giver")
ENTITY_KINDS = ("robot", "object", "table")
ENTITY_WIDTH = len(ENTITY_KINDS) + 7 + 3  # kind one-hot, pose (xyz, quaternion wxyz), size
SLOT_WIDTH = 1 + 7 + 3  # present, pose, size


@dataclass
class BaselineConfig:
    """Sizes of the MLP baselines and the padded lengths of A and C (at least the paper's settings)."""

    width: int = 256
    layers: int = 3  # hidden layers of the MLP
    seq_hidden: int = 64  # GRU state size (MLP-SEQ)
    max_actions: int = 10
    max_robots: int = 3
    max_objects: int = 7
    max_tables: int = 3
    verbs: list[str] = field(default_factory=list)  # the verb vocabulary, set from the training data

    def fit(self, records: Sequence[GraphRecord]) -> BaselineConfig:
        """Widen the slots to the training data's largest scene and sequence; collect its verbs."""
        for r, rec in enumerate(records):
            _require_meta(rec, r)
            scene, actions = rec.meta["scene"], rec.meta["actions"]
            self.max_actions = max(self.max_actions, len(actions))
            self.max_robots = max(self.max_robots, len(scene.get("robots", ())))
            self.max_objects = max(self.max_objects, len(scene.get("objects", ())))
            self.max_tables = max(self.max_tables, len(scene.get("tables", ())))
            self.verbs = sorted(set(self.verbs) | {a["verb"] for a in actions})
        return self

    @property
    def token_width(self) -> int:
        return len(self.verbs) + len(ROLES) * ENTITY_WIDTH

    @property
    def scene_width(self) -> int:
        return (self.max_robots + self.max_objects + self.max_tables) * SLOT_WIDTH


def _require_meta(rec: GraphRecord, r: int) -> None:
    missing = [k for k in META_KEYS if k not in rec.meta]
    if missing:
        raise ModelMismatchError(
            f"record {r} lacks meta {missing} that the MLP baselines read (per-variable steps, entities, "
            "entity_params; the actions and the scene); datasets written by `fnlp generate` store them"
        )
    if not (len(rec.meta["steps"]) == len(rec.meta["entities"]) == len(rec.meta["entity_params"]) == rec.num_variables):
        raise ModelMismatchError(f"record {r}: meta steps/entities/entity_params do not have one entry per variable")


def pose7(pose: Sequence[float]) -> np.ndarray:
    """A pose as xyz + quaternion wxyz, from 7 floats as they are or an upright (x, y, z, yaw)."""
    p = np.asarray(pose, dtype=np.float32)
    if p.shape == (7,):
        return p
    if p.shape == (4,):
        return np.array([p[0], p[1], p[2], math.cos(p[3] / 2), 0.0, 0.0, math.sin(p[3] / 2)], dtype=np.float32)
    raise ModelMismatchError(f"a scene pose has {p.size} numbers; expected 7 (xyz, wxyz) or 4 (x, y, z, yaw)")


def _entities(rec: GraphRecord) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    """name → (kind, pose7, size3) of every robot, object and table of the record's scene."""
    params = {name: np.asarray(p, dtype=np.float32) for name, p in zip(rec.meta["entities"], rec.meta["entity_params"])}
    scene, out = rec.meta["scene"], {}
    for kind, section in (("robot", "robots"), ("object", "objects"), ("table", "tables")):
        for item in scene.get(section, ()):
            name = item["name"]
            pose = params[name] if name in params else pose7(item.get("pose", item.get("base", [0.0] * 7)))
            size = np.asarray(item.get("size", (0.0, 0.0, 0.0)), dtype=np.float32)
            out[name] = (kind, pose, size)
    return out


def _entity_vector(entity: tuple[str, np.ndarray, np.ndarray] | None) -> np.ndarray:
    v = np.zeros(ENTITY_WIDTH, dtype=np.float32)
    if entity is not None:
        kind, pose, size = entity
        v[ENTITY_KINDS.index(kind)] = 1.0
        v[len(ENTITY_KINDS) : len(ENTITY_KINDS) + 7] = pose
        v[len(ENTITY_KINDS) + 7 :] = size
    return v


def encode_actions(rec: GraphRecord, config: BaselineConfig) -> np.ndarray:
    """A: one token per action, (len(actions), token_width)."""
    ents = _entities(rec)
    tokens = np.zeros((len(rec.meta["actions"]), config.token_width), dtype=np.float32)
    for i, action in enumerate(rec.meta["actions"]):
        if action["verb"] not in config.verbs:
            raise ModelMismatchError(f"action verb {action['verb']!r} is not among the model's verbs {config.verbs}")
        tokens[i, config.verbs.index(action["verb"])] = 1.0
        roles = [_entity_vector(ents.get(action[r]) if action.get(r) else None) for r in ROLES]
        tokens[i, len(config.verbs) :] = np.concatenate(roles)
    return tokens


def encode_scene(rec: GraphRecord, config: BaselineConfig) -> np.ndarray:
    """C: robots, objects, tables in padded slots of [present, pose, size], in the scene's order."""
    ents = _entities(rec)
    out = []
    for kind, slots in (("robot", config.max_robots), ("object", config.max_objects), ("table", config.max_tables)):
        chosen = [e for e in ents.values() if e[0] == kind][:slots]
        block = np.zeros((slots, SLOT_WIDTH), dtype=np.float32)
        for j, (_, pose, size) in enumerate(chosen):
            block[j] = np.concatenate([[1.0], pose, size])
        out.append(block.reshape(-1))
    return np.concatenate(out)


def collate_baseline(records: Sequence[GraphRecord], vocab: Vocabulary, config: BaselineConfig) -> Batch:
    """A Batch without edges but with z̃ (N, F+8), tokens (G, L, D), lengths (G,) and scene (G, Dc)."""
    for r, rec in enumerate(records):
        _require_meta(rec, r)
    batch = collate(records, vocab, edges=False)
    t = np.concatenate([np.asarray(rec.meta["steps"], dtype=np.float32) for rec in records])
    e = np.concatenate([np.asarray(rec.meta["entity_params"], dtype=np.float32).reshape(-1, 7) for rec in records])
    seqs = [encode_actions(rec, config) for rec in records]
    length = max([config.max_actions] + [len(s) for s in seqs])
    tokens = np.zeros((len(records), length, config.token_width), dtype=np.float32)
    for g, s in enumerate(seqs):
        tokens[g, : len(s)] = s
    batch.extra = {
        "z": torch.cat([batch.x, torch.from_numpy(t)[:, None], torch.from_numpy(e)], dim=1),
        "tokens": torch.from_numpy(tokens),
        "lengths": torch.tensor([len(s) for s in seqs], dtype=torch.long),
        "scene": torch.from_numpy(np.stack([encode_scene(rec, config) for rec in records])),
    }
    return batch


class MLPBaseline(nn.Module):
    """MLP on [z̃⁰_i, A padded to max_actions, C]."""

    arch = "mlp"

    def __init__(self, vocab: Vocabulary, config: BaselineConfig) -> None:
        super().__init__()
        self.vocab, self.config = vocab, config
        c = config
        self.normalize = Standardizer(self.input_width)
        self.net = mlp([self.input_width + self.state_width] + [c.width] * c.layers + [1])

    @property
    def sequence_width(self) -> int:
        return self.config.max_actions * self.config.token_width

    @property
    def input_width(self) -> int:
        """Width of the standardized per-variable input."""
        return self.vocab.feature_dim + 8 + self.sequence_width + self.config.scene_width

    @property
    def state_width(self) -> int:
        """Width of what joins after the standardizer (the GRU state of MLP-SEQ)."""
        return 0

    def collate(self, records: Sequence[GraphRecord]) -> Batch:
        return collate_baseline(records, self.vocab, self.config)

    def sequence(self, batch: Batch) -> torch.Tensor:
        """Per graph, the flat padded token sequence (cut at max_actions)."""
        tokens = batch.extra["tokens"][:, : self.config.max_actions]
        return tokens.reshape(tokens.shape[0], -1)

    def inputs(self, batch: Batch) -> torch.Tensor:
        per_graph = torch.cat([self.sequence(batch), batch.extra["scene"]], dim=1)
        return torch.cat([batch.extra["z"], per_graph[batch.graph]], dim=1)

    def observe(self, batch: Batch) -> None:
        self.normalize.observe(self.inputs(batch))

    def finish_observing(self) -> None:
        self.normalize.finish()

    def forward(self, batch: Batch, rounds: int | None = None) -> torch.Tensor:
        return self.net(self.normalize(self.inputs(batch))).squeeze(1)

    def config_dict(self) -> dict[str, Any]:
        return asdict(self.config)


class MLPSeqBaseline(MLPBaseline):
    """MLP on [z̃⁰_i, GRU(A), C]: the sequence read by a recurrent network instead of padded."""

    arch = "mlp_seq"

    def __init__(self, vocab: Vocabulary, config: BaselineConfig) -> None:
        super().__init__(vocab, config)
        self.token_normalize = Standardizer(config.token_width)
        self.gru = nn.GRU(config.token_width, config.seq_hidden, batch_first=True)

    @property
    def sequence_width(self) -> int:
        return 0  # the sequence enters as the GRU state

    @property
    def state_width(self) -> int:
        return self.config.seq_hidden

    def inputs(self, batch: Batch) -> torch.Tensor:
        return torch.cat([batch.extra["z"], batch.extra["scene"][batch.graph]], dim=1)

    def observe(self, batch: Batch) -> None:
        super().observe(batch)
        lengths = batch.extra["lengths"]
        mask = torch.arange(batch.extra["tokens"].shape[1])[None, :] < lengths[:, None]
        self.token_normalize.observe(batch.extra["tokens"][mask])

    def finish_observing(self) -> None:
        super().finish_observing()
        self.token_normalize.finish()

    def forward(self, batch: Batch, rounds: int | None = None) -> torch.Tensor:
        tokens, lengths = self.token_normalize(batch.extra["tokens"]), batch.extra["lengths"]
        packed = nn.utils.rnn.pack_padded_sequence(tokens, lengths.clamp(min=1), batch_first=True, enforce_sorted=False)
        _, h = self.gru(packed)
        state = h[-1] * (lengths > 0).float()[:, None]  # an empty sequence reads as a zero state
        x = torch.cat([self.normalize(self.inputs(batch)), state[batch.graph]], dim=1)
        return self.net(x).squeeze(1)
