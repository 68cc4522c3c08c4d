"""Corrupted volume files through cube3.io.load: an error naming the file, never a crash.

Valid files of every reader family are generated (.vti, legacy .vtk, .nrrd, .nii, .nii.gz,
raw with a layout, multi-page TIFF, a numbered PNG stack), then mutated: truncated, bytes
overwritten, header numbers replaced by edge values (0, -1, huge, NaN), a range zeroed, a
chunk duplicated. A worker subprocess (this file run as a script) loads each mutant, so a
segfault or abort in a C/C++ library (VTK, OpenImageIO, zlib, libtiff, libpng) shows as the
worker's exit status with the file it was reading, instead of killing pytest. The worker runs
with an address-space limit (RLIMIT_AS 4 GiB) so a header claiming 10^5 x 10^5 x 10^5 voxels
fails to allocate rather than swapping the machine.

Each load must either succeed with a device-ready array ((nz, ny, nx), uint8/uint16/float32,
finite) or raise cube3.io.VolumeFileError whose message contains the file's path (for a
stack: one of its files or the stack's pattern).

Mutants per format: CUBE3_FUZZ_FILES (default 40; `make reliability` runs 400). The seed is
printed; CUBE3_FUZZ_SEED replays a run.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

FILES = int(os.environ.get("CUBE3_FUZZ_FILES", "40"))
PER_FILE_S = 60.0  # generous (a loaded machine); the valid files load in well under a second
EDGE_NUMBERS = [b"0", b"-1", b"1", b"999999999", b"100000", b"1e308", b"-1e308", b"nan", b"inf", b"4294967296",
                b"-2147483648", b"", b"1.5", b"00000000000000000000007"]


# ---------------------------------------------------------------- valid files


def generate(folder: Path) -> dict[str, tuple[Path, dict]]:
    """format -> (the file to mutate, how to load it)."""
    import nibabel as nib
    import OpenImageIO as oiio
    import pyvista as pv

    sys.path.insert(0, str(Path(__file__).parent))
    from io_common import NX, NY, NZ, blob

    vol = blob(np.uint16)
    out = {}
    g = pv.ImageData(dimensions=(NX, NY, NZ), spacing=(0.5, 1, 2), origin=(1, -2, 3))
    g.point_data["density"] = vol.reshape(-1)
    for ext in ("vti", "vtk"):
        g.save(folder / f"v.{ext}")
        out[ext] = (folder / f"v.{ext}", {})
    header = (f"NRRD0004\ntype: uint16\ndimension: 3\nsizes: {NX} {NY} {NZ}\nspacings: 0.5 1 2\n"
              "encoding: raw\nendian: little\n\n")
    (folder / "v.nrrd").write_bytes(header.encode() + vol.astype("<u2").tobytes())
    out["nrrd"] = (folder / "v.nrrd", {})
    for name in ("v.nii", "v.nii.gz"):
        nib.save(nib.Nifti1Image(np.transpose(vol.astype(np.int16), (2, 1, 0)), np.diag([0.8, 0.8, 2.5, 1])),
                 str(folder / name))
        out[name.split(".", 1)[1]] = (folder / name, {})
    (folder / "v.raw").write_bytes(vol.astype("<u2").tobytes())
    out["raw"] = (folder / "v.raw", {"raw": [[NX, NY, NZ], "uint16"]})
    tif = folder / "pages.tif"
    o = oiio.ImageOutput.create(str(tif))
    specs = [oiio.ImageSpec(NX, NY, 1, oiio.UINT16) for _ in range(NZ)]
    assert o.open(str(tif), specs)
    for k in range(NZ):
        if k:
            assert o.open(str(tif), specs[k], "AppendSubimage")
        assert o.write_image(np.ascontiguousarray(vol[k])[..., None])
    o.close()
    out["tif"] = (tif, {})
    stack = folder / "stack"
    stack.mkdir()
    for k in range(NZ):
        p = stack / f"z_{k:04d}.png"
        o = oiio.ImageOutput.create(str(p))
        assert o.open(str(p), oiio.ImageSpec(NX, NY, 1, oiio.UINT8))
        assert o.write_image(np.ascontiguousarray((vol[k] >> 8).astype(np.uint8))[..., None])
        o.close()
    out["png-stack"] = (stack / "z_0005.png", {"load": str(stack / "z_%04d.png")})
    return out


# ---------------------------------------------------------------- mutations


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    b = bytearray(data)
    kind = rng.choice(["truncate", "overwrite", "header-number", "header-bytes", "zero", "duplicate"])
    n = len(b)
    if kind == "truncate":
        k = int(rng.integers(0, n))
        return bytes(b[:k]), f"truncated to {k} of {n} bytes"
    if kind == "overwrite":
        k = int(rng.integers(1, 17))
        pos = rng.integers(0, n, k)
        for p in pos:
            b[p] = int(rng.integers(0, 256))
        return bytes(b), f"{k} bytes overwritten at {sorted(int(p) for p in pos)[:8]}"
    if kind == "header-number":
        head = bytes(b[:2048])
        nums = list(re.finditer(rb"-?\d+(\.\d+)?", head))
        if nums:
            m = nums[int(rng.integers(0, len(nums)))]
            new = EDGE_NUMBERS[int(rng.integers(0, len(EDGE_NUMBERS)))]
            return bytes(b[:m.start()]) + new + bytes(b[m.end():]), f"header number {m.group().decode()!r} -> {new!r}"
        kind = "header-bytes"
    if kind == "header-bytes":
        k = int(rng.integers(1, 9))
        pos = rng.integers(0, min(n, 400), k)
        for p in pos:
            b[p] = int(rng.choice([0, 0xFF, 0x7F, 0x80, int(rng.integers(0, 256))]))
        return bytes(b), f"{k} header bytes changed at {sorted(int(p) for p in pos)}"
    if kind == "zero":
        a = int(rng.integers(0, n))
        e = min(n, a + int(rng.integers(1, 4096)))
        b[a:e] = bytes(e - a)
        return bytes(b), f"bytes {a}..{e} zeroed"
    a = int(rng.integers(0, n))
    e = min(n, a + int(rng.integers(1, 2048)))
    return bytes(b[:e]) + bytes(b[a:e]) + bytes(b[e:]), f"bytes {a}..{e} duplicated"


# ---------------------------------------------------------------- the worker (a subprocess)


def worker(jobs_path: str) -> None:
    import faulthandler
    import resource

    faulthandler.enable()
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
    from cube3 import io

    jobs = json.loads(Path(jobs_path).read_text())
    for job in jobs:
        print(json.dumps({"start": job["id"]}), flush=True)
        # A file that takes this long hangs the reader: dump where and exit (the test reports it).
        faulthandler.dump_traceback_later(PER_FILE_S, exit=True)
        res = {"id": job["id"]}
        try:
            raw = io.RawLayout(*job["raw"]) if job.get("raw") else None
            vf = io.load(job["load"], raw=raw)
            data = vf.data if isinstance(vf, io.VolumeFile) else None
            if data is not None:
                res.update(ok=True, shape=list(data.shape), dtype=str(data.dtype),
                           finite=bool(np.isfinite(data).all()) if data.dtype.kind == "f" else True)
            else:
                res.update(ok=True, shape=None, mesh=True)
        except io.VolumeFileError as exc:
            res.update(ok=False, error="VolumeFileError", message=str(exc)[:2000])
        except BaseException as exc:  # recorded, the test fails on it
            res.update(ok=False, error=type(exc).__name__, message=str(exc)[:2000])
        faulthandler.cancel_dump_traceback_later()
        print(json.dumps(res), flush=True)


# ---------------------------------------------------------------- the test


def test_corrupted_files_give_an_error_naming_the_file(tmp_path):
    seed = int(os.environ.get("CUBE3_FUZZ_SEED") or np.random.SeedSequence().entropy % (1 << 32))
    print(f"reader fuzz seed {seed} (CUBE3_FUZZ_SEED={seed} replays), {FILES} mutants per format")
    rng = np.random.default_rng(seed)
    (tmp_path / "valid").mkdir()
    valid = generate(tmp_path / "valid")
    jobs, names = [], {}
    for fmt, (src, how) in valid.items():
        data = src.read_bytes()
        for i in range(FILES):
            jid = f"{fmt}-{i}"
            mutant, what = mutate(data, rng)
            d = tmp_path / "m" / jid
            if fmt == "png-stack":  # a whole stack with one corrupted slice
                import shutil

                shutil.copytree(src.parent, d)
                target = d / src.name
                load = str(d / "z_%04d.png")
            else:
                d.mkdir(parents=True)
                target = d / src.name
                load = str(target)
            target.write_bytes(mutant)
            jobs.append({"id": jid, "load": load, "raw": how.get("raw")})
            names[jid] = (fmt, what, load, str(target))
    jobs_file = tmp_path / "jobs.json"
    jobs_file.write_text(json.dumps(jobs))
    results, crashes = {}, []
    remaining = jobs
    while remaining:  # a crash ends a worker: record it and go on with the files after it
        jobs_file.write_text(json.dumps(remaining))
        p = subprocess.run([sys.executable, __file__, "worker", str(jobs_file)], capture_output=True, text=True,
                           errors="replace", timeout=3600)
        current = None
        for line in p.stdout.splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "start" in rec:
                current = rec["start"]
            else:
                results[rec["id"]] = rec
                current = None
        if p.returncode != 0:
            assert current is not None, f"worker failed outside a file: {p.returncode}\n{p.stderr[-3000:]}"
            crashes.append((current, p.returncode, p.stderr[-1500:]))
            results[current] = {"id": current, "ok": False, "error": f"crash (exit {p.returncode})"}
        remaining = [j for j in remaining if j["id"] not in results]
    failures = []
    per_format: dict[str, dict[str, int]] = {}
    for jid, (fmt, what, load, target) in names.items():
        r = results[jid]
        c = per_format.setdefault(fmt, {"loaded": 0, "refused": 0, "bad": 0})
        if r["ok"]:
            good = r.get("mesh") or (len(r["shape"]) == 3 and r["dtype"] in ("uint8", "uint16", "float32")
                                     and r["finite"])
            c["loaded" if good else "bad"] += 1
            if not good:
                failures.append(f"{jid} ({what}): loaded as {r}")
        elif r["error"] == "VolumeFileError" and (target in r["message"] or load in r["message"]
                                                   or os.path.dirname(target) in r["message"]):
            c["refused"] += 1
        else:
            c["bad"] += 1
            failures.append(f"{jid} ({what}): {r['error']}: {r.get('message', '')[:300]}")
    for fmt, c in per_format.items():
        print(f"  {fmt:10s} {FILES} mutants: {c['loaded']} still valid, {c['refused']} refused naming the file, "
              f"{c['bad']} bad")
    for jid, rc, err in crashes:
        print(f"CRASH {jid} exit {rc}: {names[jid][1]}\n{err}")
    assert not failures, f"seed {seed}: {len(failures)} of {len(names)} files:\n" + "\n".join(failures[:30])


if __name__ == "__main__" and len(sys.argv) == 3 and sys.argv[1] == "worker":
    worker(sys.argv[2])
