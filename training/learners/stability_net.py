"""Learned stability scores: a SegNet-style encoder-decoder predicting WallE's S at every anchor cell.

    python -m training.learners.stability_net --head classes       # default budget 30 min on this CPU
    python -m training.learners.stability_net --head regression --minutes 5

The seed's idea ("What if we learnt a function to get stability scores?"): the top view of one container
and the box as input planes, a score for every cell as output, so ranking costs one forward pass
instead of scoring every anchor. Choices where the seed is silent:

- Input planes (7, L, W): heights / H; the box's footprint as a top view at the origin (1 on
  [0, dx) x [0, dy), the seed's second channel); dz / H, dx / L and dy / W as constant planes (the
  footprint plane alone gives a fully convolutional net no way to see dx at a far anchor); x / L and
  y / W, the cell's coordinates (S has the term -a4 (x + y) / (L + W), which a translation-equivariant
  net cannot see away from the walls, nor can it see x + dx <= L without x).
- Output at cell (x, y): the score of the box's minimum corner at (x, y). Labels are WallE's own S
  (the default `walle`, scale-free units) from the engine's kernels (training.anchors), scored as if
  the container were container index 0 (S's i + j counts c * L for container c, a constant offset of
  the whole map that the top view does not show), kept in float32; an anchor where the box cannot rest
  (or past L - dx) is "infeasible".
- Heads: "classes" (the seed's form): 1 + `classes` classes, 0 = infeasible, 1..classes = S in
  quantile bins of the training labels (the seed's twelve score classes, here bins of the real S, whose
  range is not the seed's integers). "regression": a feasibility logit and S standardised by the
  training labels' mean and std (BCE + MSE on the feasible cells). Infeasible anchors, most of every
  map, weigh `infeasible_weight` in the loss. Ranking key of either: the expected S, "infeasible"
  counted one label std below the lowest class centre.
- Net: SegNet's shape (conv blocks, 2 x 2 max-pooling with indices, max-unpooling with them in the
  decoder), `channels` per level, plus the input planes concatenated before the last layer (a skip,
  which SegNet does not have: the score depends on exact cells).
- Data: WallE plays training episodes (cut and generated BR-like, 587 x 233 x 220, never the
  OR-Library files); at `samples_per_episode` random steps its state of the container the box goes
  into and the box are kept, with the labels of every fitting orientation; a training step draws one
  sample and one orientation (cut: `batch` at once; BR-like: one, the map is 38 x larger).
- Validation (validation seeds, never the evaluation's): recall@10, the share of WallE's exact top-10
  (over every anchor and orientation, WallE "cells") among the model's top-10, per container type; and
  hit@M, whether WallE's best is among the model's top `m` proposals.
- Serving (`LearnedStability`): the target container (training.anchors.target_container), one
  forward pass for the box's orientations, the model's top `m` (orientation, cell) proposals checked
  and scored exactly by the kernels (training.anchors.cells_scores), the best exact S wins; when none
  of the m is feasible, every anchor is scored (WallE "cells" on that container) and it counts as a
  fallback.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from service.engine import Box, Placement, ShipmentState, warm_up
from service.policies.base import placement_from
from training.anchors import (
    REFERENCE,
    cells_scores,
    container_heights,
    heightmap_score_maps,
    score_maps,
    target_container,
    walle_scorer,
)

from .common import (
    Budget,
    CsvLog,
    curve_png,
    learner_episodes,
    learner_validation,
    parse_args,
    run_folder,
    seed_everything,
    write_json,
)

HEADS = ("classes", "regression")
N_PLANES = 7


@dataclass
class Args:
    head: str = "classes"
    """Output form: "classes" (the seed's score classes, class 0 infeasible) or "regression"."""
    classes: int = 12
    """Score classes besides "infeasible" (the seed had twelve)."""
    minutes: float = 30.0
    """Training wall-time budget (data collection excluded); about 30 min is the documented default."""
    steps: int = 0
    """Stop after this many training steps instead (0: only the time budget)."""
    cut_episodes: int = 40
    """Cut training episodes WallE plays for the data."""
    br_episodes: int = 16
    """BR-like training episodes WallE plays for the data."""
    samples_per_episode: int = 8
    """States kept per episode (random steps)."""
    base_seed: int = 20_000
    """Training episode i uses dataset seed base_seed + i (training.seeds' training range)."""
    val_episodes: int = 2
    """Validation episodes per dataset (training.seeds' validation seeds)."""
    channels: tuple[int, ...] = (16, 32, 32, 32)
    """Channels per encoder level (one 2 x 2 pooling after each)."""
    lr: float = 2e-3
    """Adam learning rate."""
    batch: int = 16
    """Cut samples per step (BR-like steps take one)."""
    infeasible_weight: float = 0.1
    """Loss weight of an infeasible anchor against a feasible one (most anchors are infeasible)."""
    br_share: float = 0.3
    """Share of the training steps on a BR-like sample."""
    eval_every: int = 300
    """Steps between validations."""
    m: int = 32
    """Proposals the served policy checks exactly."""
    seed: int = 0
    """Seed of python, numpy and torch (sampling, init)."""
    threads: int = 1
    """torch threads (the machine is shared)."""
    out: str = ""
    """Run folder (default runs/stability-<head>-<UTC time>)."""


# -- data -----------------------------------------------------------------------------------------------


@dataclass
class Sample:
    """One container's top view and one box: labels for every fitting orientation."""

    heights: np.ndarray
    """int16 (L, W)."""
    height: int
    """The container's H."""
    ext: np.ndarray
    """int64 (O, 3)."""
    scores: np.ndarray
    """float32 (O, L, W): S as in container index 0 (`labels_of`), -inf where infeasible."""

    @property
    def feasible(self) -> np.ndarray:
        return np.isfinite(self.scores)


def planes(heights: np.ndarray, height: int, ext: np.ndarray) -> np.ndarray:
    """float32 (O, N_PLANES, L, W): the input planes of each orientation (module docstring)."""
    length, width = heights.shape
    out = np.zeros((len(ext), N_PLANES, length, width), dtype=np.float32)
    out[:, 0] = heights.astype(np.float32) / height
    for o, (dx, dy, dz) in enumerate(ext):
        out[o, 1, :dx, :dy] = 1.0
        out[o, 2] = dz / height
        out[o, 3] = dx / length
        out[o, 4] = dy / width
    out[:, 5] = (np.arange(length, dtype=np.float32) / length)[:, None]
    out[:, 6] = (np.arange(width, dtype=np.float32) / width)[None, :]
    return out


def labels_of(state: ShipmentState, c: int, box: Box) -> np.ndarray:
    """float32 (O, L, W): S of every anchor of container c's top view, scored as container index 0 (the
    maps of score_maps(state, c, box) less their constant c * L share of the i + j term)."""
    ext, _ = state.fitting_extents(box)
    spec = state.container
    levels = np.full((len(ext), spec.length, spec.width), -1, dtype=np.int32)
    scores = np.full((len(ext), spec.length, spec.width), -np.inf, dtype=np.float32)
    scorer, weights = walle_scorer(REFERENCE)
    heightmap_score_maps(
        container_heights(state, c), 0, ext, spec.height, int(state.support), scorer, weights, levels, scores
    )
    return scores


def collect(episodes: Sequence[Any], per_episode: int, rng: np.random.Generator) -> list[Sample]:
    """WallE plays each episode; at `per_episode` random steps the chosen container and the box are kept."""
    walle = REFERENCE
    samples: list[Sample] = []
    for ep in episodes:
        state = ShipmentState(ep.container, ep.max_containers)
        n = len(ep.boxes)
        picks = set(rng.choice(n, size=min(per_episode, n), replace=False).tolist())
        for i, box in enumerate(ep.boxes):
            p = walle.choose(state, box)
            if p is None:
                continue
            if i in picks:
                ext, _ = state.fitting_extents(box)
                hm = container_heights(state, p.container)
                labels = labels_of(state, p.container, box)
                samples.append(Sample(hm.astype(np.int16), ep.container.height, ext, labels))
            state.place(p)
    return samples


# -- the net ------------------------------------------------------------------------------------------------


class StabilityNet(nn.Module):
    """SegNet-shaped: per level conv-ReLU-conv-ReLU then 2x2 max-pool (indices kept); the decoder
    unpools with those indices and convolves back; the input planes join before the output layer."""

    def __init__(self, channels: Sequence[int], out_channels: int):
        super().__init__()
        self.enc = nn.ModuleList()
        self.dec = nn.ModuleList()
        prev = N_PLANES
        for ch in channels:
            self.enc.append(nn.Sequential(nn.Conv2d(prev, ch, 3, padding=1), nn.ReLU(), nn.Conv2d(ch, ch, 3, padding=1),
                                          nn.ReLU()))
            prev = ch
        ups = [*channels[:-1][::-1], channels[0]]
        for ch_in, ch_out in zip(channels[::-1], ups, strict=True):
            self.dec.append(nn.Sequential(nn.Conv2d(ch_in, ch_out, 3, padding=1), nn.ReLU()))
        self.pool = nn.MaxPool2d(2, return_indices=True)
        self.unpool = nn.MaxUnpool2d(2)
        self.head = nn.Sequential(nn.Conv2d(channels[0] + N_PLANES, channels[0], 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(channels[0], out_channels, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips: list[tuple[torch.Tensor, torch.Size]] = []
        h = x
        for block in self.enc:
            h = block(h)
            size = h.shape
            h, idx = self.pool(h)
            skips.append((idx, size))
        for block, (idx, size) in zip(self.dec, reversed(skips), strict=True):
            h = self.unpool(h, idx, output_size=size[-2:])
            h = block(h)
        out: torch.Tensor = self.head(torch.cat([h, x], dim=1))
        return out


@dataclass
class Labels:
    """How S becomes targets and back: the class bin edges and centres, the regression's mean and std."""

    edges: np.ndarray
    centres: np.ndarray
    mean: float
    std: float

    @classmethod
    def fit(cls, samples: Sequence[Sample], classes: int) -> Labels:
        values = np.concatenate([s.scores[s.feasible].astype(np.float64) for s in samples])
        qs = np.quantile(values, np.linspace(0, 1, classes + 1))
        centres = np.array([values[(values >= lo) & (values <= hi)].mean() if np.any((values >= lo) & (values <= hi))
                            else (lo + hi) / 2 for lo, hi in itertools.pairwise(qs)])
        return cls(qs[1:-1].copy(), centres, float(values.mean()), float(values.std() + 1e-9))

    def classes_of(self, scores: np.ndarray) -> np.ndarray:
        """int64: 0 infeasible, 1 + bin of S."""
        finite = np.isfinite(scores)
        out = np.zeros(scores.shape, dtype=np.int64)
        out[finite] = 1 + np.searchsorted(self.edges, scores[finite].astype(np.float64), side="right")
        return out

    def to_json(self) -> dict[str, Any]:
        return {"edges": self.edges.tolist(), "centres": self.centres.tolist(), "mean": self.mean, "std": self.std}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Labels:
        return cls(np.array(d["edges"]), np.array(d["centres"]), float(d["mean"]), float(d["std"]))


def out_channels(head: str, classes: int) -> int:
    if head not in HEADS:
        raise ValueError(f"head must be one of {HEADS}, got {head!r}")
    return 1 + classes if head == "classes" else 2


def ranking_key(raw: torch.Tensor, head: str, labels: Labels) -> torch.Tensor:
    """(O, C, L, W) net output -> (O, L, W) key, higher ranks first: the expected S with "infeasible"
    worth one label std below the lowest class centre (a smooth key: P(feasible) and S trade off)."""
    floor = float(labels.centres.min()) - labels.std
    if head == "classes":
        prob = torch.softmax(raw, dim=1)
        values = torch.as_tensor(np.concatenate([[floor], labels.centres]), dtype=prob.dtype).view(1, -1, 1, 1)
        return (prob * values).sum(dim=1)
    p_feasible = torch.sigmoid(raw[:, 0])
    s = raw[:, 1] * labels.std + labels.mean
    return p_feasible * s + (1 - p_feasible) * floor


def loss_of(raw: torch.Tensor, scores: np.ndarray, head: str, labels: Labels, infeasible_weight: float) -> torch.Tensor:
    """Cross-entropy over the classes, or BCE (feasible) + MSE (S on the feasible cells); the infeasible
    anchors, most of any map, weigh `infeasible_weight` against a feasible one."""
    feasible = np.isfinite(scores)
    if head == "classes":
        target = torch.from_numpy(labels.classes_of(scores))
        weight = torch.ones(raw.shape[1])
        weight[0] = infeasible_weight
        return nn.functional.cross_entropy(raw, target, weight=weight)
    f = torch.from_numpy(feasible.astype(np.float32))
    w = f + infeasible_weight * (1 - f)
    bce = (nn.functional.binary_cross_entropy_with_logits(raw[:, 0], f, reduction="none") * w).sum() / w.sum()
    if not feasible.any():
        return bce
    target = torch.from_numpy(((np.where(feasible, scores, 0).astype(np.float64) - labels.mean) / labels.std)
                              .astype(np.float32))
    mse = ((raw[:, 1] - target) ** 2 * f).sum() / f.sum()
    return bce + mse


# -- validation -----------------------------------------------------------------------------------------


def top_cells(key: np.ndarray, n: int) -> np.ndarray:
    """Flat indices of the n highest keys of an (O, L, W) array, ties to the lower (o, x, y) index."""
    flat = key.reshape(-1)
    n = min(n, flat.size)
    part = np.argpartition(-flat, n - 1)[:n]
    return part[np.lexsort((part, -flat[part]))]


def walle_top(scores: np.ndarray, n: int) -> np.ndarray:
    """WallE's exact top-n anchors (flat (o, x, y) indices), by its tie order (x, then y, then o)."""
    o, x, y = np.nonzero(np.isfinite(scores))
    s = scores[o, x, y].astype(np.float64)
    order = np.lexsort((o, y, x, -s))[:n]
    return np.ravel_multi_index((o[order], x[order], y[order]), scores.shape)


@torch.no_grad()
def predict_key(net: StabilityNet, heights: np.ndarray, height: int, ext: np.ndarray, head: str,
                labels: Labels) -> np.ndarray:
    """The (O, L, W) ranking key. A container side shorter than 2^levels (a 10 x 10 bin) is padded to it
    as if by full columns (heights plane 1, the others 0) for the pooling, and the output cropped back."""
    x = torch.from_numpy(planes(heights, height, ext))
    length, width = heights.shape
    side = 2 ** len(net.enc)
    pad_x, pad_y = max(0, side - length), max(0, side - width)
    if pad_x or pad_y:
        x = torch.nn.functional.pad(x, (0, pad_y, 0, pad_x))
        x[:, 0, length:, :] = 1.0
        x[:, 0, :, width:] = 1.0
    raw = net(x)[:, :, :length, :width]
    return ranking_key(raw, head, labels).numpy()


def validate(net: StabilityNet, samples: Sequence[Sample], head: str, labels: Labels, m: int) -> dict[str, float]:
    """recall@10 against WallE's exact top-10, hit@m of WallE's best, and the share of the model's top-10
    that is feasible."""
    recall, hit, feasible = [], [], []
    net.eval()
    for s in samples:
        scores = s.scores.astype(np.float32)
        if not np.isfinite(scores).any():
            continue
        key = predict_key(net, s.heights.astype(np.int32), s.height, s.ext, head, labels)
        truth = walle_top(scores, 10)
        mine = top_cells(key, max(10, m))
        recall.append(len(np.intersect1d(truth, mine[:10])) / len(truth))
        hit.append(float(truth[0] in mine[:m]))
        feasible.append(float(np.isfinite(scores.reshape(-1)[mine[:10]]).mean()))
    net.train()
    return {"recall10": float(np.mean(recall)), f"hit{m}": float(np.mean(hit)),
            "top10_feasible": float(np.mean(feasible))}


# -- training --------------------------------------------------------------------------------------------


def train(args: Args) -> Path:
    rng = seed_everything(args.seed, args.threads)
    out = run_folder(args.out, f"stability-{args.head}")
    write_json(out / "args.json", dataclasses.asdict(args))
    warm_up()
    t0 = time.perf_counter()
    cut = collect(learner_episodes("cut", args.base_seed, args.cut_episodes), args.samples_per_episode, rng)
    br = collect(learner_episodes("br-like", args.base_seed + args.cut_episodes, args.br_episodes),
                 args.samples_per_episode, rng)
    val = {name: collect(learner_validation(name, args.val_episodes), args.samples_per_episode, rng)
           for name in ("cut", "br-like")}
    print(f"data: {len(cut)} cut + {len(br)} BR-like samples, {time.perf_counter() - t0:.0f} s", flush=True)
    labels = Labels.fit(cut + br, args.classes)
    net = StabilityNet(args.channels, out_channels(args.head, args.classes))
    optimizer = torch.optim.Adam(net.parameters(), lr=args.lr)
    log = CsvLog(out / "log.csv")
    budget = Budget(args.minutes, args.steps)
    step, losses, best = 0, [], -1.0
    while not budget.over(step):
        use_br = bool(br) and rng.random() < args.br_share
        pool = br if use_br else cut
        picks = [pool[int(rng.integers(len(pool)))] for _ in range(1 if use_br else args.batch)]
        os_ = [int(rng.integers(len(s.ext))) for s in picks]
        x = np.concatenate([planes(s.heights.astype(np.int32), s.height, s.ext[o : o + 1])
                            for s, o in zip(picks, os_, strict=True)])
        y = np.stack([s.scores[o].astype(np.float32) for s, o in zip(picks, os_, strict=True)])
        loss = loss_of(net(torch.from_numpy(x)), y, args.head, labels, args.infeasible_weight)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
        step += 1
        if step % args.eval_every == 0 or budget.over(step):
            row: dict[str, Any] = {"step": step, "seconds": round(budget.elapsed, 1), "loss": float(np.mean(losses))}
            losses = []
            for name, samples in val.items():
                for k, v in validate(net, samples, args.head, labels, args.m).items():
                    row[f"{name}_{k}"] = v
            log.write(row)
            print(row, flush=True)
            score = row["cut_recall10"] + row["br-like_recall10"]
            if score > best:
                best = score
                save(out / "best.pt", net, args, labels)
    log.close()
    save(out / "last.pt", net, args, labels)
    curve_png(log.rows, "step", [("cut_recall10", "recall@10 cut (validation)"),
                                 ("br-like_recall10", "recall@10 BR-like (validation)"),
                                 ("cut_top10_feasible", "top-10 feasible share, cut")],
              out / "learning_curve.png", f"learned stability scores ({args.head}): validation", "share")
    curve_png(log.rows, "step", [("loss", "training loss")], out / "loss.png", f"{args.head} loss", "loss")
    write_json(out / "summary.json", {"steps": step, "seconds": budget.elapsed, "best_recall_sum": best,
                                      "samples": {"cut": len(cut), "br-like": len(br)}, "last": log.rows[-1]})
    return out


def save(path: Path, net: StabilityNet, args: Args, labels: Labels) -> None:
    torch.save({"state_dict": net.state_dict(), "args": dataclasses.asdict(args), "labels": labels.to_json()}, path)


def load(path: Path) -> tuple[StabilityNet, str, Labels]:
    blob = torch.load(path, weights_only=False)
    a = blob["args"]
    net = StabilityNet(tuple(a["channels"]), out_channels(a["head"], a["classes"]))
    net.load_state_dict(blob["state_dict"])
    net.eval()
    return net, str(a["head"]), Labels.from_json(blob["labels"])


# -- serving --------------------------------------------------------------------------------------------


@dataclass
class LearnedStability:
    """The learned scores as a candidate generator (module docstring, "Serving")."""

    net: StabilityNet
    head: str
    labels: Labels
    m: int = 32
    name: str = "stability_net"
    fallbacks: int = field(default=0, init=False)
    decisions: int = field(default=0, init=False)

    def choose(self, state: ShipmentState, box: Box) -> Placement | None:
        c = target_container(state, box)
        if c is None:
            return None
        self.decisions += 1
        ext, orient_idx = state.fitting_extents(box)
        key = predict_key(self.net, container_heights(state, c), state.container.height, ext, self.head, self.labels)
        proposals = top_cells(key, self.m)
        cells = np.stack(np.unravel_index(proposals, key.shape), axis=1)
        levels, scores = cells_scores(state, c, box, cells)
        if not np.isfinite(scores).any():
            self.fallbacks += 1
            maps = score_maps(state, c, box)
            best = walle_top(maps.scores, 1)[0]
            o, x, y = np.unravel_index(best, maps.scores.shape)
            return placement_from(box, orient_idx, np.array([c, x, y, maps.levels[o, x, y], o]),
                                  float(maps.scores[o, x, y]))
        t = int(np.argmax(scores))  # first of equal scores: the model's better-ranked proposal
        o, x, y = (int(v) for v in cells[t])
        return placement_from(box, orient_idx, np.array([c, x, y, levels[t], o]), float(scores[t]))


def policy_from(path: Path, m: int = 32) -> LearnedStability:
    net, head, labels = load(path)
    return LearnedStability(net, head, labels, m, name=f"stability_net:{head}")


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(Args, argv, "python -m training.learners.stability_net", __doc__.split("\n\n")[0])
    out_channels(args.head, args.classes)
    print(f"wrote {train(args)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
