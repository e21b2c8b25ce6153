"""Mapping-iteration and render micro-benchmarks and a small quality check for the octree sub-map.

Library side of ``bench perf``: builds and trains a :class:`~ngel.mapping.submap.SubMap` from a
scene (default 7-Scenes redkitchen through its config, so with colour registration) or a dataset
folder, times training iterations or full-view renders and returns plain dicts. :func:`against`
runs the same benchmark for another revision (this file as the worker, that revision's ``ngel``)
interleaved with the working tree, so a speed claim is a ratio measured in one run.
"""
from __future__ import annotations

import inspect
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ngel.config import DecoderConfig, OctreeConfig, TrainConfig

DEFAULT_SCENE = "7scenes/redkitchen"  # configs/7scenes/redkitchen.yaml -> ../shared/data/7scenes-redkitchen
REPO = Path(__file__).resolve().parent.parent


def scene_dataset(scene: str | None, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """A scene name (``configs/<dataset>/<scene>.yaml``, with that config's dataset settings such as
    7-Scenes colour registration, plus ``dataset.*`` overrides ``KEY=VALUE``) or a dataset folder
    (layout detected, layout defaults) -> the dataset config as a plain dict with an absolute path,
    so that another checkout (``--against``) reads the same frames."""
    from bench.errors import BenchError
    from bench.loaders import detect_kind
    from bench.scenes import resolve_scene
    from ngel.config import load_config, parse_override, to_dict

    scene = scene or DEFAULT_SCENE
    if os.path.isdir(scene):
        kind = detect_kind(scene)
        if kind is None:
            raise FileNotFoundError(f"{scene}: layout not recognised")
        tree = {"dataset.kind": kind, "dataset.path": str(Path(scene).resolve())}
        path = None
    else:
        try:
            path = resolve_scene(scene)
        except BenchError as e:
            raise FileNotFoundError(f"{scene}: neither a dataset folder nor a scene name ({e})") from None
        tree = {}
    for o in overrides:
        k, v = parse_override(o)
        tree[k if k.startswith("dataset.") else "dataset." + k] = v
    d = to_dict(load_config(path, tree).dataset)
    if d["path"] and not os.path.isabs(d["path"]):
        d["path"] = str((REPO / d["path"]).resolve())
    return d


def open_dataset(dataset: dict):
    """``bench.loaders`` sequence (``len``, ``load(i) -> Frame``) of a :func:`scene_dataset` dict."""
    from bench.loaders import open_sequence
    from ngel.config import config_from_dict

    return open_sequence(config_from_dict({"dataset": dataset}).dataset)


def open_scene(scene: str | None, overrides: list[str] | tuple[str, ...] = ()):
    """See :func:`scene_dataset`; returns the opened sequence."""
    return open_dataset(scene_dataset(scene, overrides))


def build_submap(scene, frames: range, kf_every: int, octree: OctreeConfig, decoder: DecoderConfig, train: TrainConfig,
                 iters_per_kf: int = 0, device: str = "cpu", log=None, policy=None, **submap_kw):
    """Insert every ``kf_every``-th frame of ``frames`` as a keyframe (anchor = first), or the
    frames ``policy`` (a :class:`ngel.tracking.keyframe_policy.KeyframePolicy`, on the dataset poses)
    picks, and train ``iters_per_kf`` iterations after each. ``submap_kw`` (e.g. ``precision``)
    go to the SubMap. Returns (submap, keyframe ids, per-kf stats)."""
    from ngel.mapping.submap import SubMap

    sm = None
    kf_ids, stats = [], []
    for i in frames:
        if policy is None and (i - frames.start) % kf_every:
            continue
        fr = scene.load(i)
        if policy is not None and not policy.is_keyframe(fr.gt_pose):
            continue
        if sm is None:
            sm = SubMap(fr.gt_pose, octree, decoder, train, device=device, **submap_kw)
        sm.add_keyframe(i, fr, fr.gt_pose)
        kf_ids.append(i)
        if iters_per_kf:
            extra = getattr(train, "first_iters", 0) if len(kf_ids) == 1 else 0  # warm-up (older revisions: none)
            losses, ms, spr = _train_lists(sm.train(iters_per_kf + extra))
            stats.append({"kf": i, "loss_first": losses[0], "loss_last": losses[-1], "ms": float(np.sum(ms))})
            if log:
                log(f"kf {i}: loss {losses[0]:.4f} -> {losses[-1]:.4f}, {np.mean(ms):.1f} ms/iter, "
                    f"{np.mean(spr):.1f} samples/ray, {sm.octree.n_voxels} voxels")
    return sm, kf_ids, stats


def _train_lists(st) -> tuple[list[float], list[float], list[float]]:
    """``SubMap.train``'s record -> (losses, iteration ms, samples per ray); also an older
    revision's dict (``--against`` runs this module over another checkout)."""
    if isinstance(st, dict):
        return st["loss"], st["ms"], st["samples_per_ray"]
    return list(st.losses), list(st.iter_ms), list(st.samples_per_ray)


class _MappingBench:
    """A sub-map built (and trained: ``build_iters`` per keyframe at M = 1000) from a scene; each
    :meth:`block` times ``iters`` mapping iterations (trace + forward + loss + backward + step)."""

    def __init__(self, dataset: dict, rays: int = 1000, threads: int = 0, compile: bool = False, frames: int = 300,
                 kf_every: int = 10, window: int = 5, truncation: float | None = None, flush_denormal: bool = True,
                 far_margin: float | None = None, build_iters: int = 10, settings: dict | None = None) -> None:
        if threads:
            torch.set_num_threads(threads)
        self.fd = bool(torch.set_flush_denormal(flush_denormal)) and flush_denormal
        sc = open_dataset(dataset)
        self.oc, dc, tc = OctreeConfig(), DecoderConfig(), TrainConfig(rays_per_iter=1000, window=window)
        if truncation is not None:
            self.oc.truncation = truncation
        if far_margin is not None:
            self.oc.train_far_margin = far_margin
        self.settings = _apply_settings({"octree": self.oc, "decoder": dc, "train": tc}, settings or {})
        sub_kw = {}
        if "mapper.precision" in (settings or {}):  # a SubMap argument; older revisions have none (fp32)
            from ngel.mapping.submap import SubMap

            if "precision" in inspect.signature(SubMap).parameters:
                sub_kw["precision"] = self.settings["mapper.precision"] = str((settings or {})["mapper.precision"])
        t0 = time.perf_counter()
        self.sm, self.kf_ids, _ = build_submap(sc, range(0, min(frames, len(sc))), kf_every, self.oc, dc, tc,
                                               iters_per_kf=build_iters, **sub_kw)
        self.build_s = time.perf_counter() - t0
        if compile:
            self.sm.compile()
        self.rays, self.win, self.compile, self.build_iters = rays, self.kf_ids[-window:], compile, build_iters
        self.ms: list[float] = []
        self.cpu: list[float] = []
        self.spr: list[float] = []
        self.gspr: list[float] = []

    def block(self, iters: int, warmup: int = 0) -> None:
        for it in range(warmup + iters):
            batch = self.sm.sample_rays(self.win, self.rays)
            t, c = time.perf_counter(), time.process_time()
            st = self.sm.train_step(batch)
            dt, dc_ = (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
            if it >= warmup:
                self.ms.append(dt)
                self.cpu.append(dc_)
                self.spr.append(_stat(st, "samples_per_ray"))
                self.gspr.append(_stat(st, "grad_samples_per_ray", _stat(st, "samples_per_ray")))

    def result(self) -> dict:
        sm, ms, cpu = self.sm, self.ms, self.cpu
        mem = sm.memory_breakdown()
        return {
            "rays": self.rays,
            "ms_per_iter_p50": round(float(np.percentile(ms, 50)), 2),
            "ms_per_iter_p90": round(float(np.percentile(ms, 90)), 2),
            "cpu_ms_per_iter_p50": round(float(np.percentile(cpu, 50)), 2),
            "samples_per_ray": round(float(np.mean(self.spr)), 2),
            "grad_samples_per_ray": round(float(np.mean(self.gspr)), 2),
            "load_avg_1min": round(os.getloadavg()[0], 2),
            "n_voxels": sm.octree.n_voxels,
            "n_corners": sm.features.n_corners,
            "map_mb": round(sm.memory_bytes() / 1e6, 3),
            "map_mb_with_caches": round((sm.memory_bytes() + mem["caches"]) / 1e6, 3),
            "memory_bytes": mem,
            "torch_threads": torch.get_num_threads(),
            "flush_denormal": self.fd,
            "compile": bool(self.compile),
            "truncation": self.oc.truncation,
            "train_far_margin": self.oc.train_far_margin,
            "settings": self.settings,
            "keyframes": len(self.kf_ids),
            "build_iters_per_kf": self.build_iters,
            "build_s": round(self.build_s, 2),
            "iters": len(ms),
        }


class _RenderBench:
    """A trained sub-map (as :class:`_MappingBench`); each :meth:`block` renders ``views`` full
    views (every 10th frame's pose from frame 5 on, cycling), timing each ``SubMap.render``."""

    def __init__(self, dataset: dict, frames: int = 300, threads: int = 0, build_iters: int = 10,
                 settings: dict | None = None, **kw) -> None:
        self.mb = _MappingBench(dataset, frames=frames, threads=threads, build_iters=build_iters, settings=settings, **kw)
        sc = open_dataset(dataset)
        self.views = [sc.load(i) for i in range(5, min(frames, len(sc)), 10)][:10]
        self.ms: list[float] = []
        self.next = 0  # views rendered so far (warm-up included)

    def block(self, iters: int, warmup: int = 0) -> None:
        sm = self.mb.sm
        for it in range(warmup + iters):
            fr = self.views[self.next % len(self.views)]
            self.next += 1
            t = time.perf_counter()
            sm.render(fr.gt_pose, fr.intrinsics)
            if it >= warmup:
                self.ms.append((time.perf_counter() - t) * 1e3)

    def result(self) -> dict:
        sm, fr = self.mb.sm, self.views[0]
        work = getattr(sm, "render_work", None)
        return {
            "what": "render", "width": fr.intrinsics.width, "height": fr.intrinsics.height,
            "ms_per_view_p50": round(float(np.percentile(self.ms, 50)), 1),
            "ms_per_view_min": round(float(np.min(self.ms)), 1),
            "views": len(self.ms),
            "decoded_fraction": round(work[1] / max(1, work[0]), 3) if work else 1.0,
            "samples_per_pixel": round(work[0] / max(1, self.next) / (fr.intrinsics.width * fr.intrinsics.height), 2)
            if work else None,
            "load_avg_1min": round(os.getloadavg()[0], 2), "torch_threads": torch.get_num_threads(),
            "n_voxels": sm.octree.n_voxels, "keyframes": len(self.mb.kf_ids),
            "build_iters_per_kf": self.mb.build_iters, "settings": self.mb.settings,
        }


def _stat(st, name: str, default=None):
    """A train_step statistic from a dict or a (frozen dataclass) record."""
    if isinstance(st, dict):
        return st.get(name, default)
    return getattr(st, name, default)


def check_settings(settings: dict, quality: bool = False) -> None:
    """ConfigError naming the key for a ``--set`` setting this checkout's sub-map configs lack or whose
    value is outside its field's domain (:func:`_apply_settings` skips unknown keys silently, for the
    other revision of ``--against``). ``quality``: ``keyframes.*`` is a setting too."""
    from ngel.config import ConfigError, KeyframePolicyConfig, MapperConfig, build_section, set_dotted

    sections = {"octree": OctreeConfig, "decoder": DecoderConfig, "train": TrainConfig}
    if quality:
        sections["keyframes"] = KeyframePolicyConfig
    for key, v in settings.items():
        if key == "mapper.precision":
            build_section(MapperConfig, {"precision": v}, "mapper")
            continue
        sect, _, name = key.partition(".")
        if sect not in sections or not name:
            valid = ", ".join([f"{k}.*" for k in sections] + ["mapper.precision", "dataset.*"])
            raise ConfigError(f"unknown bench perf setting '{key}' (valid: {valid})")
        tree: dict = {}
        set_dotted(tree, name, v)
        build_section(sections[sect], tree, sect)


def _apply_settings(cfgs: dict, settings: dict) -> dict:
    """``{"train.skip_weight": 0.0, ...}`` onto the config dataclasses; keys a checkout's configs
    lack are skipped (another revision may predate them). Returns the settings applied."""
    applied = {}
    for key, v in settings.items():
        sect, _, name = key.partition(".")
        cfg = cfgs.get(sect)
        if cfg is not None and hasattr(cfg, name):
            setattr(cfg, name, type(getattr(cfg, name))(v))
            applied[key] = v
    return applied


BENCHES = {"mapping": _MappingBench, "render": _RenderBench}


def perf_mapping(scene: str | None = None, rays: int = 1000, iters: int = 20, warmup: int = 3, dataset: dict | None = None,
                 profile: str | None = None, **kw) -> dict:
    """Time mapping iterations on a sub-map built and trained from a real scene (see
    :class:`_MappingBench` for the keyword arguments); ``profile``: also write a torch.profiler
    table of 5 more iterations there. Returns the JSON-able result dict."""
    b = _MappingBench(dataset or scene_dataset(scene), rays=rays, **kw)
    b.block(iters, warmup)
    res = {**b.result(), "warmup": warmup}
    if profile:
        from torch.profiler import ProfilerActivity, profile as tprof

        with tprof(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(5):
                b.sm.train_step(b.sm.sample_rays(b.win, rays))
        Path(profile).write_text(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=40))
    return res


def perf_render(scene: str | None = None, views: int = 3, warmup: int = 1, dataset: dict | None = None, **kw) -> dict:
    """ms per full-resolution view of one trained sub-map (see :class:`_RenderBench`)."""
    b = _RenderBench(dataset or scene_dataset(scene), **kw)
    b.block(views, warmup)
    return b.result()


def against(what: str, rev: str, kwargs: dict, rounds: int = 3, iters: int = 10, warmup: int = 2, log=None) -> dict:
    """Run benchmark ``what`` for the working tree and for revision ``rev`` (``git archive`` into a
    temporary folder) in two worker processes that each build their map once, then time
    ``rounds`` interleaved blocks of ``iters`` (new, old, old, new, ...). ``kwargs`` (with a
    ``dataset`` dict) go to both. Returns both results and the ratio old / new of the p50 times."""
    import shutil
    import subprocess
    import sys
    import tempfile

    from bench.errors import BenchError

    r = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", rev + "^{commit}"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise BenchError(f"--against {rev}: not a revision of {REPO}")
    sha = r.stdout.strip()
    tmp = tempfile.mkdtemp(prefix="ngel-against-")
    procs = {}
    try:
        arc = subprocess.run(f"git -C '{REPO}' archive {sha} | tar -x -C '{tmp}'", shell=True, capture_output=True, text=True)
        if arc.returncode != 0:
            raise BenchError(f"--against {rev}: git archive failed ({arc.stderr.strip().splitlines()[-1:]})")
        roots = {"new": REPO, "old": Path(tmp)}
        for label, root in roots.items():  # build both maps (sequentially: they compete for the cores otherwise)
            env = {**os.environ, "PYTHONPATH": str(root)}
            procs[label] = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), what, json.dumps(kwargs)],
                                            cwd=str(root), env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                            stderr=subprocess.PIPE, text=True)
            _expect(procs[label], label, "ready")
            if log:
                log(f"{label}: map built")
        for i in range(rounds):
            for label in (("new", "old") if i % 2 == 0 else ("old", "new")):
                procs[label].stdin.write(json.dumps({"iters": iters, "warmup": warmup if i < 2 else 0}) + "\n")
                procs[label].stdin.flush()
                _expect(procs[label], label, "done")
        res = {}
        for label, p in procs.items():
            p.stdin.write("result\n")
            p.stdin.flush()
            res[label] = json.loads(_expect(p, label, "{"))
            p.stdin.close()
            p.wait(timeout=60)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        shutil.rmtree(tmp, ignore_errors=True)
    key = "ms_per_iter_p50" if what == "mapping" else "ms_per_view_p50"
    out = {"what": what, "against": sha[:10], "rounds": rounds, "new": res["new"], "old": res["old"],
           "speedup_p50": round(res["old"][key] / res["new"][key], 2)}
    if what == "mapping":
        out["speedup_cpu_p50"] = round(res["old"]["cpu_ms_per_iter_p50"] / res["new"]["cpu_ms_per_iter_p50"], 2)
    return out


def _expect(p, label: str, prefix: str) -> str:
    from bench.errors import BenchError

    line = p.stdout.readline()
    if not line.startswith(prefix):
        err = p.stderr.read().strip().splitlines() if p.poll() is not None or not line else []
        raise BenchError(f"bench perf worker ({label} checkout) failed: {(err[-1:] or [line.strip() or 'no output'])[0]}")
    return line


def _worker(what: str, kwargs: dict) -> None:
    """Worker side of :func:`against`: build, then one timed block per request line on stdin."""
    b = BENCHES[what](**kwargs)
    print("ready", flush=True)
    for line in sys.stdin:
        if line.strip() == "result":
            print(json.dumps(b.result()), flush=True)
            return
        req = json.loads(line)
        b.block(req["iters"], req.get("warmup", 0))
        print("done", flush=True)


def quality(scene: str | None = None, frames: int = 300, kf_every: int = 10, iters_per_kf: int | None = None,
            rays: int | None = None, final_iters: int = 0, held_out: tuple[int, ...] = (5, 55, 105, 155, 205, 255),
            stride: int = 2, threads: int = 0, truncation: float | None = None, log=print,
            settings: dict | None = None, dataset_overrides: tuple[str, ...] = (), seed: int = 0) -> dict:
    """Train one sub-map on ``frames`` frames with the dataset poses (every ``kf_every``-th a
    keyframe), then render held-out frames: depth L1 [cm] over valid GT depth and PSNR [dB],
    at pixel ``stride``. ``settings``: ``train.*``/``octree.*``/``decoder.*`` fields of the sub-map
    (as ``bench perf mapping --set``) and ``keyframes.*`` (:class:`~ngel.config.KeyframePolicyConfig`;
    ``kf_every`` is its ``every``). Returns the JSON-able result dict (with wall times)."""
    if threads:
        torch.set_num_threads(threads)
    torch.set_flush_denormal(True)
    sc = open_scene(scene, dataset_overrides)
    from ngel.config import KeyframePolicyConfig
    from ngel.render.normalize import normalize_by_acc
    from ngel.tracking.keyframe_policy import KeyframePolicy

    oc, dc, tc, kc = OctreeConfig(), DecoderConfig(), TrainConfig(), KeyframePolicyConfig()
    applied = _apply_settings({"octree": oc, "decoder": dc, "train": tc, "keyframes": kc}, settings or {})
    policy = KeyframePolicy(kf_every, kc) if kc.policy != "rate" else None
    if truncation is not None:
        oc.truncation = truncation
    if iters_per_kf is not None:
        tc.iters_per_keyframe = iters_per_kf
    if rays is not None:
        tc.rays_per_iter = rays
    t0 = time.perf_counter()
    sm, kf_ids, stats = build_submap(sc, range(0, min(frames, len(sc))), kf_every, oc, dc, tc,
                                     iters_per_kf=tc.iters_per_keyframe, log=log, policy=policy, seed=seed)
    if final_iters:
        sm.train(final_iters, window_ids=sm.keyframe_ids)
    train_s = time.perf_counter() - t0
    per = []
    t1 = time.perf_counter()
    for i in held_out:
        if i >= min(frames, len(sc)):
            continue
        fr = sc.load(i)
        r = sm.render(fr.gt_pose, fr.intrinsics, stride=stride)
        gt_d = fr.depth[::stride, ::stride]
        gt_c = fr.rgb[::stride, ::stride].astype(np.float32) / 255.0
        v = gt_d > 0
        l1 = float(np.abs(r.depth[v] - gt_d[v]).mean() * 100)
        mse = float(((r.rgb - gt_c) ** 2).mean())
        per.append({"frame": i, "depth_l1_cm": round(l1, 2), "psnr": round(-10 * np.log10(max(mse, 1e-10)), 2),
                    "acc_mean": round(float(r.acc[v].mean()), 3)})
        if not oc.render_normalize:  # the same render divided by acc (octree.render_normalize), for comparison
            dn, cn = normalize_by_acc(r.depth, r.rgb, r.acc)
            per[-1]["depth_l1_cm_norm"] = round(float(np.abs(dn[v] - gt_d[v]).mean() * 100), 2)
            per[-1]["psnr_norm"] = round(-10 * np.log10(max(float(((cn - gt_c) ** 2).mean()), 1e-10)), 2)
        if log:
            log(f"held-out {i}: {per[-1]}")
    render_s = time.perf_counter() - t1
    return {
        "frames": min(frames, len(sc)), "keyframes": len(kf_ids), "iters_per_kf": tc.iters_per_keyframe,
        "rays": tc.rays_per_iter, "final_iters": final_iters, "stride": stride,
        "depth_l1_cm": round(float(np.mean([p["depth_l1_cm"] for p in per])), 2),
        "psnr": round(float(np.mean([p["psnr"] for p in per])), 2),
        **{k: round(float(np.mean([p[k] for p in per])), 2) for k in ("depth_l1_cm_norm", "psnr_norm") if per and k in per[0]},
        "per_frame": per, "train_wall_s": round(train_s, 1), "render_wall_s": round(render_s, 1),
        "ms_per_iter_mean": round(float(np.sum([s["ms"] for s in stats]) / max(1, len(stats) * tc.iters_per_keyframe)), 1),
        "n_voxels": sm.octree.n_voxels, "map_mb": round(sm.memory_bytes() / 1e6, 3),
        "torch_threads": torch.get_num_threads(), "settings": applied, "seed": seed,
    }


if __name__ == "__main__":  # ``python bench/perf.py WHAT JSON``: the worker of :func:`against`
    _worker(sys.argv[1], json.loads(sys.argv[2]))
