"""What a viewer measured of a stream, level by level (`cube3 view`, the benchmark)."""
from __future__ import annotations

import statistics

from .frames import Frame


def level_of(f: Frame) -> str:
    """The frame's level as a short label (its stage; for reduced frames also the reduction)."""
    if f.level is not None:
        return f.level.name
    return "interactive" if f.interactive else "full"


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def by_level(frames: list[Frame], sent: dict[int, float]) -> list[dict]:
    """One row per level, in order of first appearance: frames, frames/s (frames of the level
    over the time since each one's predecessor), update -> frame latency (ms; each update
    counted once, at the first frame listing it in update_ids, against sent[update_id], a
    perf_counter time), mean kB, median render and encode ms."""
    rows: dict[str, dict] = {}
    prev = None
    for f in frames:
        r = rows.setdefault(level_of(f), {"level": level_of(f), "frames": 0, "span_s": 0.0, "latency": [],
                                          "bytes": [], "render": [], "encode": []})
        r["frames"] += 1
        if prev is not None:
            r["span_s"] += f.received - prev.received
        prev = f
        r["latency"] += [(f.received - sent[u]) * 1e3 for u in f.update_ids if u in sent]
        r["bytes"].append(len(f.data))
        r["render"].append(f.render_ms)
        r["encode"].append(f.encode_ms)
    out = []
    for r in rows.values():
        lat = r.pop("latency")
        out.append({"level": r["level"], "frames": r["frames"],
                    "fps": r["frames"] / r["span_s"] if r["span_s"] > 0 else float("nan"),
                    "latency_p50_ms": _pct(lat, 50), "latency_p95_ms": _pct(lat, 95), "updates": len(lat),
                    "kB_mean": statistics.fmean(r["bytes"]) / 1e3, "render_ms_median": statistics.median(r["render"]),
                    "encode_ms_median": statistics.median(r["encode"])})
    return out


def format_levels(rows: list[dict]) -> str:
    lines = [f"  {'level':<34} {'frames':>6} {'fps':>7} {'p50 ms':>7} {'p95 ms':>7} {'kB':>7} "
             f"{'render':>7} {'encode':>7}"]
    for r in rows:
        lines.append(f"  {r['level']:<34} {r['frames']:>6} {r['fps']:>7.1f} {r['latency_p50_ms']:>7.1f} "
                     f"{r['latency_p95_ms']:>7.1f} {r['kB_mean']:>7.1f} {r['render_ms_median']:>7.1f} "
                     f"{r['encode_ms_median']:>7.1f}")
    return "\n".join(lines)
