"""Training: pre-train the embedding on the synthetic set (distance head), then train the action MLP
on the grasp set -- DM frozen (pre-trained embedding frozen), DM unfrozen (pre-trained, fine-tuned),
DM end-to-end (no pre-training).

Every run folder holds config.json (the full run config), metrics.jsonl (one line per epoch),
last.pt (to resume) and best.pt (lowest validation loss: the one evaluated), each a full checkpoint.
``debug=True`` shrinks any run to a few steps on tiny data (the tests use it).
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from pipeline.common.config import changed_fields, to_dict, with_defaults
from pipeline.common.errors import InputError
from pipeline.common.io import append_jsonl, read_json, read_jsonl, write_json
from pipeline.common.seeding import make_rng

from .checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from .representation import check_representation, frame_anchors, input_dim, make_inputs, model_config_for, to_frame

MODES = ("frozen", "unfrozen", "end_to_end")


@dataclass
class PretrainConfig:
    """Pre-training of the embedding on synthetic (state, next state) pairs."""

    data: str = ""  # grasp dataset folder; base clouds come from its train split only
    representation: str = "cluster"  # cluster | full | flow
    model: str = "dm-small"  # architecture (pipeline/action_model/configs/NAME.json) or a JSON path
    n_pairs: int = 4000  # synthetic pairs (paper: 4000)
    n_base: int = 40  # clay states the modifications are applied to
    max_pre_steps: int = 2  # random modifications applied to the state first (0..this), then one more
    gamma: float = 0.5  # target = gamma * CD + (1 - gamma) * EMD
    label_scale: float = 1000.0  # target units per metre (1000: millimetres)
    val_fraction: float = 0.1  # pairs held out for validation
    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0
    max_steps_per_epoch: int = 0  # 0: the whole set each epoch


@dataclass
class ActionConfig:
    """Training of the action MLP (and, unless frozen, the embedding) on the grasp set."""

    data: str = ""  # grasp dataset folder
    representation: str = "cluster"  # must match the pre-trained checkpoint's
    model: str = "dm-small"  # architecture for end_to_end (frozen/unfrozen take the checkpoint's)
    mode: str = "frozen"  # frozen | unfrozen | end_to_end
    pretrained: str = ""  # pre-training checkpoint (best.pt) for frozen and unfrozen
    epochs: int = 150
    batch_size: int = 32
    lr: float = 1e-3  # action MLP (and the embedding for end_to_end)
    embed_lr: float = 1e-4  # the pre-trained embedding when unfrozen
    weight_decay: float = 1e-4
    seed: int = 0
    max_steps_per_epoch: int = 0  # 0: the whole set each epoch
    # Symmetry augmentation (augment.py): each training item turned about the vertical axis through its
    # state centroid (rz turned with it, kept in the data's rz range) and/or mirrored. Off: the paper's.
    augment_rotate: bool = False
    augment_mirror: bool = False
    # the primitive the model predicts: trained on that primitive's tuples only (grasp: large and small
    # grasps; press: presses, in the 5D layout with d the closed width); 'all' trains on every tuple
    primitive: str = "grasp"
    # the press tuples' goals: the clay each press made ('observed', the paper's), or the paper's flatten of the
    # selected cluster at the weight that lowers it as far (relabel.py: the form of goal the pipeline gives)
    goals: str = "observed"


def debug_config(cfg):
    """The same run shrunk to seconds: tiny model, tiny data, two epochs of two steps."""
    small = {"epochs": 2, "max_steps_per_epoch": 2, "batch_size": 4, "model": "dm-tiny"}
    if isinstance(cfg, PretrainConfig):
        small.update(n_pairs=24, n_base=4)
    return replace(cfg, **small)


# --- data ------------------------------------------------------------------------------------------

_INPUT_MEMO: dict = {}


def dataset_inputs(ds, representation: str, n_points: int, cache_dir: str | Path | None = None):
    """(state, goal) model inputs of a GraspDataset, (T, n, C) each; memoised in-process and cached as
    npz under ``cache_dir`` when given (the flow representation runs CPD per tuple, so this matters)."""
    import hashlib

    h = hashlib.sha256(np.asarray(ds.episode).tobytes() + np.asarray(ds.selected).tobytes()
                       + np.asarray(ds.actions).tobytes() + np.asarray(ds.state_clusters[:, :, :4]).tobytes()
                       + np.asarray(ds.next_clusters[:, :, :4]).tobytes()  # goals relabeled (relabel.py) differ
                       ).hexdigest()[:16]
    key = f"{representation}-{n_points}-{len(ds)}-{h}"
    if key in _INPUT_MEMO:
        return _INPUT_MEMO[key]
    path = Path(cache_dir) / f"inputs-{key}.npz" if cache_dir is not None else None
    if path is not None and path.exists():
        with np.load(path) as z:
            out = z["state"], z["goal"]
    else:
        out = make_inputs(representation, ds, n_points)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")  # two table1 processes may share a cache
            np.savez(tmp, state=out[0], goal=out[1])
            tmp.replace(path)
    if len(_INPUT_MEMO) > 32:
        _INPUT_MEMO.clear()
    _INPUT_MEMO[key] = out
    return out


def dataset_targets(ds, representation: str) -> np.ndarray:
    """The normalised actions (T, 5) a policy on ``representation`` is trained toward: world actions,
    or for a framed representation the same actions in each item's frame (representation.to_frame)."""
    return to_frame(ds.actions_normalized(), frame_anchors(representation, ds))


def _load_grasp_dataset(path: str):
    from .grasp_data import load_dataset

    if not path:
        raise InputError("no grasp dataset given (--data DIR, made by `sculpt train collect`)", field="data")
    return load_dataset(path)


# --- the training loop -----------------------------------------------------------------------------

class _Run:
    """Bookkeeping of one run folder: config, metrics lines, checkpoints, resume."""

    def __init__(self, out: str | Path, kind: str, cfg, resume: bool):
        self.out = Path(out)
        self.kind, self.cfg = kind, cfg
        self.metrics = self.out / "metrics.jsonl"
        self.last, self.best = self.out / "last.pt", self.out / "best.pt"
        if self.last.exists() and not resume:
            raise InputError("run folder already holds a run; pass --resume to continue it or use a new --out",
                             file=str(self.out))
        if self.last.exists():
            _check_resumable(self.out / "config.json", cfg)
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / "config.json", {"kind": kind, "config": to_dict(cfg)})


RESUME_MAY_CHANGE = ("epochs",)  # a resumed run may be trained for longer; anything else is another run


def _check_resumable(path: Path, cfg) -> None:
    """Refuse to resume a run folder whose recorded config differs from ``cfg`` in a field other than
    RESUME_MAY_CHANGE (resuming would mix two runs' training); a field the record lacks (it predates the
    field) counts as its default."""
    if not path.exists():
        return
    old = with_defaults(read_json(path).get("config", {}), type(cfg))
    new = to_dict(cfg)
    changed = changed_fields(old, new, ignore=RESUME_MAY_CHANGE)
    if changed:
        k = changed[0]
        raise InputError(f"cannot resume: the run was made with {k}={old.get(k)!r}, this call asks for "
                         f"{new.get(k)!r}" + (f" (and {len(changed) - 1} more field(s))" if len(changed) > 1 else "")
                         + "; use a new --out", file=str(path), field=k, value=new.get(k))


@contextmanager
def _denormals_flushed():
    """Treat denormal floats as zero while training: on x86 CPUs arithmetic on them is many times slower,
    and training drifts into them (an augmented run's epochs grew from 2.7 s to 14 s). Process-wide in
    torch, so it is undone on the way out (torch's default is off)."""
    import torch

    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


@_denormals_flushed()
def fit(model, optimizer, train: tuple, val: tuple, loss_fn: Callable, *, run: _Run, epochs: int,
        batch_size: int, seed: int, max_steps: int = 0, progress: bool = True, save_kw: dict,
        transform: Callable | None = None) -> dict:
    """Generic loop over arrays ``train`` = (state, goal, target) with resume from run.last.

    loss_fn(model, state, goal, target) -> (loss tensor, metrics dict). Validation is the mean loss
    over ``val`` (no grad, eval mode). ``transform(batch tensors, generator) -> batch tensors`` is applied
    to every training batch (augmentation; its generator is seeded per epoch, so a resumed run draws
    the same). Returns {"best_val", "epochs", "history"}.
    """
    import torch

    start, best, history = 0, math.inf, []
    if run.last.exists():
        blob = read_checkpoint(run.last)
        model.load_state_dict(blob["state_dict"])
        if blob.get("optimizer"):
            optimizer.load_state_dict(blob["optimizer"])
        start, history = int(blob["epoch"]), list(blob["history"])
        best = blob["best_val"] if blob["best_val"] is not None else math.inf
    n = len(train[0])
    if n == 0:
        raise InputError("the training set is empty", field="data")
    steps = math.ceil(n / batch_size)
    if max_steps:
        steps = min(steps, max_steps)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn(f"{run.kind}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
                  TimeRemainingColumn(), disable=not progress) as bar:
        task = bar.add_task("", total=epochs * steps, completed=start * steps)
        for epoch in range(start, epochs):
            t0 = time.perf_counter()
            model.train()
            order = make_rng(seed, "shuffle", epoch).permutation(n)
            gen = (torch.Generator().manual_seed(int(make_rng(seed, "augment", epoch).integers(2**62)))
                   if transform is not None else None)
            total, count = 0.0, 0
            for s in range(steps):
                idx = order[s * batch_size:(s + 1) * batch_size]
                if len(idx) < 2:  # BatchNorm needs two samples
                    continue
                batch = [torch.as_tensor(a[idx]) for a in train]
                if transform is not None:
                    batch = transform(batch, gen)
                loss, _ = loss_fn(model, *batch)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                total += float(loss.detach()) * len(idx)
                count += len(idx)
                bar.advance(task)
            val_loss = evaluate_loss(model, val, loss_fn, batch_size) if len(val[0]) else float("nan")
            line = {"epoch": epoch + 1, "train_loss": total / max(count, 1), "val_loss": val_loss,
                    "epoch_s": time.perf_counter() - t0}
            history.append(line)
            bar.update(task, description=f"epoch {epoch + 1} train {line['train_loss']:.4g} val {val_loss:.4g}")
            score = val_loss if not math.isnan(val_loss) else line["train_loss"]
            if score < best:
                best = score
                save_checkpoint(run.best, model, optimizer=None, epoch=epoch + 1, best_val=best, history=history,
                                **save_kw)
            save_checkpoint(run.last, model, optimizer=optimizer, epoch=epoch + 1, best_val=best, history=history,
                            **save_kw)
            append_jsonl(run.metrics, line)  # after last.pt: a kill never leaves a line for an unsaved epoch
    if not run.best.exists():  # resumed a finished run, or zero epochs
        save_checkpoint(run.best, model, epoch=start, best_val=None if best == math.inf else best,
                        history=history, **save_kw)
    return {"best_val": best, "epochs": epochs, "history": history}


def evaluate_loss(model, data: tuple, loss_fn: Callable, batch_size: int = 64) -> float:
    """Mean of loss_fn over arrays ``data`` in eval mode without gradients."""
    import torch

    was = model.training
    model.eval()
    total, n = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(data[0]), batch_size):
            batch = [torch.as_tensor(a[i:i + batch_size]) for a in data]
            loss, _ = loss_fn(model, *batch)
            total += float(loss) * len(batch[0])
            n += len(batch[0])
    model.train(was)
    return total / max(n, 1)


def _distance_loss(model, state, goal, target):
    pred, reg = model.predict_distance(state, goal)
    mse = ((pred - target) ** 2).mean()
    return mse + model.cfg.ft_reg * reg, {"mse": float(mse.detach())}


def _latent_action_loss(model, z, anchor, target):
    """Action loss from precomputed latents (DM frozen: the embedding is fixed, so z is too); anchor is
    the normalised state centroid (B, 3) a centred model predicts the grasp point from."""
    mse = ((model.action_from_latent(z, anchor) - target) ** 2).mean()
    return mse, {"mse": float(mse.detach())}


def state_anchors(state: np.ndarray) -> np.ndarray:
    """(T, N, C) model inputs -> (T, 3) float32 normalised xyz centroids (the anchors of a centred model)."""
    import torch

    from .model import normalized_centroid

    if len(state) == 0:
        return np.zeros((0, 3), np.float32)
    return normalized_centroid(torch.as_tensor(np.asarray(state, np.float32))).numpy()


def _action_loss(model, state, goal, target):
    pred, reg = model.predict_action(state, goal)
    mse = ((pred - target) ** 2).mean()
    loss = mse if model.embedding_frozen else mse + model.cfg.ft_reg * reg
    return loss, {"mse": float(mse.detach())}


# --- pre-training ----------------------------------------------------------------------------------

def build_pretrain_set(cfg: PretrainConfig, progress: bool = True):
    """The synthetic pairs for ``cfg`` from the train split of its grasp dataset."""
    from .pretrain_data import make_pretrain_set

    ds = _load_grasp_dataset(cfg.data).part("train")
    if len(ds) == 0:
        raise InputError("the grasp dataset's train split is empty", file=cfg.data)
    rng = make_rng(cfg.seed, "pretrain-set")
    base = ds.initial_states()[rng.permutation(len(ds))[:cfg.n_base]]
    return make_pretrain_set(base, cfg.n_pairs, rng, max_pre_steps=cfg.max_pre_steps)


def pretrain(cfg: PretrainConfig, out: str | Path, *, resume: bool = False, debug: bool = False,
             progress: bool = True, pairs=None) -> Path:
    """Pre-train an embedding (with its distance head); returns the path of best.pt.

    ``pairs``: a ready PretrainSet (else built from cfg.data and cached as out/pretrain_set.npz).
    """
    import torch

    from .model import create_model
    from .pretrain_data import PretrainSet

    if debug:
        cfg = debug_config(cfg)
    check_representation(cfg.representation)
    run = _Run(out, "pretrain", cfg, resume)
    torch.manual_seed(cfg.seed)
    model = create_model(model_config_for(cfg.model, cfg.representation), in_dim=input_dim(cfg.representation))
    set_path = run.out / "pretrain_set.npz"
    if pairs is None:  # built once per run folder; a caller passing pairs (table1) stores them itself
        pairs = PretrainSet.load(set_path) if set_path.exists() else build_pretrain_set(cfg, progress)
        if not set_path.exists():
            pairs.save(set_path)
    in_path = run.out / f"inputs-{cfg.representation}.npz"
    if in_path.exists():
        with np.load(in_path) as z:
            state, goal = z["state"], z["goal"]
    else:
        state, goal = make_inputs(cfg.representation, pairs, model.cfg.n_points)
        np.savez(in_path, state=state, goal=goal)
    target = (pairs.target(cfg.gamma) * cfg.label_scale).astype(np.float32)
    perm = make_rng(cfg.seed, "pretrain-split").permutation(len(pairs))
    n_val = int(round(cfg.val_fraction * len(pairs)))
    vi, ti = perm[:n_val], perm[n_val:]
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    save_kw = dict(kind="pretrain", config=to_dict(cfg), model_name=cfg.model, representation=cfg.representation,
                   label={"gamma": cfg.gamma, "scale": cfg.label_scale})
    fit(model, opt, (state[ti], goal[ti], target[ti]), (state[vi], goal[vi], target[vi]), _distance_loss,
        run=run, epochs=cfg.epochs, batch_size=cfg.batch_size, seed=cfg.seed, max_steps=cfg.max_steps_per_epoch,
        progress=progress, save_kw=save_kw)
    return run.best


# --- action training -------------------------------------------------------------------------------

def build_action_model(cfg: ActionConfig):
    """The model an action run starts from: the pre-trained checkpoint (frozen / unfrozen) or a new one."""
    import torch

    from .model import create_model

    if cfg.mode not in MODES:
        raise InputError(f"unknown mode '{cfg.mode}'. Available: {', '.join(MODES)}", field="mode")
    torch.manual_seed(cfg.seed)
    if cfg.mode == "end_to_end":
        return create_model(model_config_for(cfg.model, cfg.representation),
                            in_dim=input_dim(cfg.representation)), cfg.model
    if not cfg.pretrained:
        raise InputError(f"mode '{cfg.mode}' needs a pre-training checkpoint (--pretrained PATH)", field="pretrained")
    model, blob = load_checkpoint(cfg.pretrained)
    if blob["representation"] != cfg.representation:
        raise InputError(f"the checkpoint was pre-trained on '{blob['representation']}', not "
                         f"'{cfg.representation}'", file=cfg.pretrained)
    torch.manual_seed(cfg.seed)  # the action head starts from a seed-dependent init
    for layer in model.action_head:
        if hasattr(layer, "reset_parameters"):
            layer.reset_parameters()
    model.freeze_embedding(cfg.mode == "frozen")
    return model, blob["model_name"]


def train_actions(cfg: ActionConfig, out: str | Path, *, resume: bool = False, debug: bool = False,
                  progress: bool = True, data=None) -> Path:
    """Train the action model on the grasp set's train split (val split for model selection).

    ``data``: a ready GraspDataset (else loaded from cfg.data). Returns the path of best.pt.
    """
    import torch

    if debug:
        cfg = debug_config(cfg)
    check_representation(cfg.representation)
    ds = data if data is not None else _load_grasp_dataset(cfg.data)
    ds = ds.of_primitive(cfg.primitive)
    if cfg.goals != "observed":
        from .relabel import GOALS, as_flatten_subgoals

        if cfg.goals not in GOALS:
            raise InputError(f"unknown goals '{cfg.goals}'. Available: {', '.join(GOALS)}", field="goals",
                             value=cfg.goals)
        ds = as_flatten_subgoals(ds)  # the press tuples' goals (a grasp set has none to relabel)
    if not len(ds.part("train")):
        raise InputError(f"the dataset has no {cfg.primitive} tuples in its train split", file=cfg.data or None,
                         field="primitive", value=cfg.primitive)
    run = _Run(out, "actions", cfg, resume)
    model, model_name = build_action_model(cfg)
    cache = None
    tr, va = ds.part("train"), ds.part("val")
    s_tr, g_tr = dataset_inputs(tr, cfg.representation, model.cfg.n_points, cache)
    s_va, g_va = dataset_inputs(va, cfg.representation, model.cfg.n_points, cache)
    if cfg.mode == "unfrozen":
        groups = [{"params": model.embedding.parameters(), "lr": cfg.embed_lr},
                  {"params": model.action_head.parameters(), "lr": cfg.lr}]
    else:
        groups = [{"params": [p for p in model.parameters() if p.requires_grad], "lr": cfg.lr}]
    opt = torch.optim.Adam(groups, lr=cfg.lr, weight_decay=cfg.weight_decay)
    save_kw = dict(kind="actions", config=to_dict(cfg), model_name=model_name, representation=cfg.representation)
    t_tr = dataset_targets(tr, cfg.representation)
    transform = _augmentation(cfg, t_tr)
    if cfg.mode == "frozen" and transform is None and not model.reads_clouds:
        # a frozen embedding maps each input to a fixed latent: embed once
        from .baselines import embed_batches

        train = (embed_batches(model, s_tr, g_tr), state_anchors(s_tr), t_tr)
        val = (embed_batches(model, s_va, g_va) if len(va) else np.zeros((0, model.cfg.latent_dim), np.float32),
               state_anchors(s_va), dataset_targets(va, cfg.representation))
        loss_fn = _latent_action_loss
    else:
        train = (s_tr, g_tr, t_tr)
        val = (s_va, g_va, dataset_targets(va, cfg.representation))
        loss_fn = _action_loss
    fit(model, opt, train, val, loss_fn, run=run, epochs=cfg.epochs, batch_size=cfg.batch_size, seed=cfg.seed,
        max_steps=cfg.max_steps_per_epoch, progress=progress, save_kw=save_kw, transform=transform)
    return run.best


def _augmentation(cfg: ActionConfig, targets: np.ndarray) -> Callable | None:
    """The batch transform of cfg's symmetry augmentation, or None when it is off."""
    from .augment import Augmentation, augment_batch, rz_limit_of
    from .representation import FRAMED

    aug = Augmentation(rotate=cfg.augment_rotate, mirror=cfg.augment_mirror, rz_limit=rz_limit_of(targets))
    if not aug.active:
        return None
    framed = cfg.representation in FRAMED
    return lambda batch, gen: list(augment_batch(*batch, aug, gen, framed=framed))


def read_metrics(run_dir: str | Path) -> list[dict]:
    """The metrics lines of a run folder (epoch, train_loss, val_loss, epoch_s)."""
    return read_jsonl(Path(run_dir) / "metrics.jsonl")
