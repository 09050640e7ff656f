"""Hostile input (issue 13): lying headers, corrupt compressed streams, special output files,
read-only installs, unreadable inputs. Every case must end in a typed error quickly.

Cases that used to hang, eat gigabytes or abort run in a child process with a timeout and an
address-space limit, so a regression fails the test instead of taking the test run down.
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import socket
import stat
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cloud2grid.cli import app
from cloud2grid.core.errors import ConfigError, CorruptFileError, InputNotFoundError, OutputError
from cloud2grid.io.atomic import atomic_write_bytes, check_output_target
from cloud2grid.io.readers import read_cloud
from cloud2grid.io.readers._isolate import IsolatedDecodeError, decode_isolated
from tests.conftest import DATA

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
from pathlib import Path
from cloud2grid.core.errors import Cloud2GridError
from cloud2grid.io.readers import read_cloud
from cloud2grid.io.mapfile import read_map
from cloud2grid.io.npz import read_npz
from cloud2grid.pipelines.config import resolve_config
from cloud2grid.frames.camera import load_camera_info
calls = {"cloud": read_cloud, "map": read_map, "npz": read_npz,
         "config": lambda p: resolve_config(None, p), "camera": load_camera_info}
for line in sys.stdin:
    kind, path = line.split(maxsplit=1)
    t0 = time.perf_counter()
    try:
        opts = {"intrinsics": "primesense"} if path.strip().endswith((".png", ".tiff", ".pgm")) else {}
        calls[kind](Path(path.strip()), **opts)
        out = {"ok": True}
    except Cloud2GridError as exc:
        out = {"error": type(exc).__name__, "message": exc.problem, "exit": exc.exit_code}
    except BaseException as exc:
        out = {"untyped": type(exc).__name__, "message": str(exc)[:300]}
    out["seconds"] = time.perf_counter() - t0
    print(json.dumps(out), flush=True)
"""


def _limit() -> None:
    limit = 6 << 30  # far less than the 5.9 GB a lying PCD COUNT used to take
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def read_in_child(cases: list[tuple[str, Path]], timeout: float = 120.0) -> list[dict]:
    """Read every (kind, path) in one child process with an address-space limit and a timeout."""
    lines = "".join(f"{kind} {path}\n" for kind, path in cases)
    res = subprocess.run(
        [sys.executable, "-c", _CHILD], input=lines, capture_output=True, text=True, timeout=timeout,
        preexec_fn=_limit, cwd=ROOT,
    )  # fmt: skip
    assert res.returncode == 0, f"child died ({res.returncode}): {res.stderr[-2000:]}"
    return [json.loads(line) for line in res.stdout.splitlines()]


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _hostile_files(d: Path) -> list[tuple[str, Path, str, str]]:
    """(kind, path, expected error class, expected message regex) of every hostile case."""
    cases: list[tuple[str, Path, str, str]] = []

    def add(kind: str, name: str, data: bytes | str, error: str, message: str) -> None:
        p = d / name
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        cases.append((kind, p, error, message))

    pcd = (DATA / "fastgicp_sub.pcd").read_bytes()
    add("cloud", "count.pcd", pcd.replace(b"COUNT 1 1 1 1", b"COUNT 1 1 1 2147483647"), "CorruptFileError",
        r"PCD header says 1080 points \(binary, 8589934600 bytes each\) but the data holds 0 points")  # fmt: skip
    huge = pcd.replace(b"WIDTH 1080", b"WIDTH 4294967295").replace(b"POINTS 1080", b"POINTS 4294967295")
    add("cloud", "points.pcd", huge, "CorruptFileError", r"PCD header says 4294967295 points")
    comp = bytearray((DATA / "office1_crop.pcd").read_bytes())
    at = comp.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    n = 1 << 26  # 1 GiB uncompressed from a 20 KB block
    head = bytes(comp[:at]).replace(b"WIDTH 64", b"WIDTH %d" % n).replace(b"HEIGHT 48", b"HEIGHT 1")
    head = head.replace(b"POINTS 3072", b"POINTS %d" % n)
    body = struct.pack("<II", struct.unpack("<I", comp[at : at + 4])[0], n * 16) + bytes(comp[at + 8 :])
    add("cloud", "lzf.pcd", head + body, "CorruptFileError", r"more than LZF can expand")

    las = bytearray((DATA / "autzen_sub.las").read_bytes())
    las[100:104] = b"\xff\xff\xff\xff"  # number of VLRs: laspy looped to gigabytes on this
    add("cloud", "vlrs.las", bytes(las), "CorruptFileError", r"LAS header says 4294967295 VLRs")
    laz = bytearray((DATA / "autzen_sub.laz").read_bytes())
    laz[100:104] = b"\xff\xff\xff\xff"
    add("cloud", "vlrs.laz", bytes(laz), "CorruptFileError", r"LAS header says 4294967295 VLRs")
    laz = (DATA / "autzen_sub.laz").read_bytes()
    mid = len(laz) // 2  # one byte less: lzrs asked for 32 GB for the chunk table and aborted
    add(
        "cloud",
        "deleted.laz",
        laz[:mid] + laz[mid + 1 :],
        "CorruptFileError",
        r"LAZ chunk table at byte \d+ has version",
    )
    count = bytearray(laz)
    count[107:111] = struct.pack("<I", 4_000_000_000)
    add(
        "cloud",
        "count.laz",
        bytes(count),
        "CorruptFileError",
        r"more than 1000:1: the point count is corrupt",
    )

    ply = (
        (DATA / "fastgicp_sub_ascii.ply")
        .read_bytes()
        .replace(b"element vertex 1080", b"element vertex 4294967296")
    )
    add("cloud", "count.ply", ply, "CorruptFileError", r"PLY header says 4294967296 vertex elements")

    npy = bytearray((DATA / "fastgicp_sub.npy").read_bytes())
    npy = npy.replace(b"(1080, 4)", b"(1099511627776, 4)")
    add("cloud", "shape.npy", bytes(npy), "CorruptFileError", r"NPY header says shape \(1099511627776, 4\)")
    npy = (
        (DATA / "fastgicp_sub.npy")
        .read_bytes()
        .replace(b"(1080, 4)", b"(99999999999, 99999999999, 99999999999)")
    )
    add("cloud", "overflow.npy", npy, "CorruptFileError", r"NPY header says shape")
    import io

    cols = (
        io.BytesIO()
    )  # no points, so no data to check, but 4 billion columns to make fields of (was a hang)
    np.lib.format.write_array_header_1_0(
        cols, {"descr": "<f4", "fortran_order": False, "shape": (0, 80, 2**32 - 1)}
    )
    add("cloud", "columns.npy", cols.getvalue(), "MissingFieldsError", r"4294967295 values per point")

    member = io.BytesIO()
    np.lib.format.write_array(member, np.zeros((2, 3), np.float32))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("xyz.npy", member.getvalue())
    zbytes = bytearray(buf.getvalue())  # declare a 4 GB member in the central directory
    cd = zbytes.rindex(b"PK\x01\x02")
    zbytes[cd + 24 : cd + 28] = struct.pack("<I", 0xFFFFFFF0)
    add("cloud", "member.npz", bytes(zbytes), "CorruptFileError", r"declares 4294967280 bytes from")

    png = (DATA / "grabber_depth_crop.png").read_bytes()
    ihdr = bytearray(png[16:29])
    ihdr[0:8] = struct.pack(">II", 100_000, 100_000)
    add("cloud", "dims.png", png[:8] + _png_chunk(b"IHDR", bytes(ihdr)) + png[33:], "CorruptFileError",
        r"PNG header says 100000 x 100000 pixels")  # fmt: skip
    tif = bytearray((DATA / "grabber_depth_crop.tiff").read_bytes())
    order = "<" if tif[:2] == b"II" else ">"
    ifd = struct.unpack(order + "I", tif[4:8])[0]
    for k in range(struct.unpack(order + "H", tif[ifd : ifd + 2])[0]):
        e = ifd + 2 + 12 * k
        tag, kind_, _count = struct.unpack(order + "HHI", tif[e : e + 8])
        if tag in (256, 257):
            if kind_ == 3:
                tif[e + 8 : e + 10] = struct.pack(order + "H", 60000)
            else:
                tif[e + 8 : e + 12] = struct.pack(order + "I", 60000)
    add("cloud", "dims.tiff", bytes(tif), "CorruptFileError", r"TIFF header says 60000 x 60000 pixels")

    meta = "resolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    add("map", "nested.yaml", "image: m.pgm\n" + meta + "x: " + "[" * 5000 + "]" * 5000 + "\n",
        "CorruptFileError", r"not valid YAML: YAML nested deeper than 100 levels")  # fmt: skip
    (d / "big.pgm").write_bytes(b"P2\n2 1\n255\n99999999999999999999 0\n")
    add(
        "map",
        "bigvalue.yaml",
        "image: big.pgm\n" + meta,
        "CorruptFileError",
        r"bad plain PGM: a pixel value is not a number",
    )
    (d / "wide.pgm").write_bytes(b"P5\n2000000000 2000000000\n255\n\x00")
    add(
        "map",
        "wide.yaml",
        "image: wide.pgm\n" + meta,
        "CorruptFileError",
        r"truncated PGM: header says 2000000000x2000000000",
    )
    add(
        "map",
        "longname.yaml",
        "image: " + "x" * 5000 + ".pgm\n" + meta,
        "CorruptFileError",
        r"map image name .* is unusable",
    )
    bomb = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]\n" for k in range(1, 10)
    )
    add(
        "config",
        "bomb.yaml",
        bomb + "resolution: *a9\n",
        "ConfigError",
        r"expands to more than 1,000,000 nodes",
    )
    add(
        "config",
        "nested_cfg.yaml",
        "resolution: " + "[" * 5000 + "\n",
        "ConfigError",
        r"nested deeper than 100",
    )
    add(
        "config",
        "method_list.yaml",
        "method: [1, 2]\n",
        "ConfigError",
        r"'method' must be a method name, got \[1, 2\]",
    )
    add("camera", "camera.yaml", "camera_matrix: {rows: 3, cols: 3, data: [" + "9" * 400 + ", 0, 1, 0, 1, 1, 0, 0, 1]}\n",
        "ConfigError", r"camera_info camera_matrix must hold numbers")  # fmt: skip
    add("camera", "camera_size.yaml", "image_width: [1]\nimage_height: 480\nK: [525, 0, 319.5, 0, 525, 239.5, 0, 0, 1]\n",
        "ConfigError", r"image size must be whole pixels")  # fmt: skip

    from cloud2grid.core.grid import GridSpec, OccupancyGrid
    from cloud2grid.io.npz import grid_to_npz_bytes

    good = grid_to_npz_bytes(OccupancyGrid(GridSpec(0.1, 3, 2), np.zeros((2, 3), np.int8)))
    with zipfile.ZipFile(io.BytesIO(good)) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    deep = '{"format": "x", "a": ' + "[" * 100000 + "]" * 100000 + "}"
    arr = io.BytesIO()
    np.lib.format.write_array(arr, np.array(deep))
    members["meta.npy"] = arr.getvalue()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    add(
        "npz",
        "deepjson.npz",
        out.getvalue(),
        "CorruptFileError",
        r"inconsistent grid archive: RecursionError",
    )
    versioned = bytearray(good)  # "version needed to extract" 25.5: zipfile raised NotImplementedError
    cd = versioned.index(b"PK\x01\x02")
    versioned[cd + 6] = 255
    add(
        "npz",
        "version.npz",
        bytes(versioned),
        "CorruptFileError",
        r"not a valid NPZ archive: NotImplementedError",
    )
    add(
        "cloud", "blank.pgm", b"P5" + b" " * 32, "CorruptFileError", r"PNM header is malformed"
    )  # was a regex hang
    npy1 = (DATA / "fastgicp_sub.npy").read_bytes()
    add(
        "cloud",
        "version.npy",
        npy1[:6] + b"\x01\x03" + npy1[8:],
        "CorruptFileError",
        r"unknown format version 1\.3",
    )
    add(
        "cloud",
        "longheader.npy",
        npy1[:6] + b"\x02\x00" + struct.pack("<I", 2_000_000_000) + npy1[10:],
        "CorruptFileError",
        r"it says it is 2000000000 bytes long",
    )  # numpy read that much first
    return cases


def test_hostile_headers_end_in_typed_errors_quickly(tmp_path: Path) -> None:
    cases = _hostile_files(tmp_path)
    results = read_in_child([(k, p) for k, p, _, _ in cases])
    assert len(results) == len(cases)
    for (_kind, path, error, message), got in zip(cases, results, strict=True):
        assert "untyped" not in got, f"{path.name}: untyped {got}"
        assert got.get("error") == error, f"{path.name}: {got}"
        assert re.search(message, got["message"]), f"{path.name}: {got['message']!r} !~ {message!r}"
        assert got["exit"] == (2 if error == "ConfigError" else 3)
        assert got["seconds"] < 10.0, f"{path.name} took {got['seconds']:.1f} s"


# --------------------------------------------------------------------------- LAZ in a child process


def test_decode_isolated_returns_the_buffer() -> None:
    def fill(out: memoryview) -> None:
        out[:] = bytes(range(10))

    assert bytes(decode_isolated(fill, 10, timeout=30)[:10]) == bytes(range(10))


def test_decode_isolated_survives_abort_hang_and_errors() -> None:
    with pytest.raises(IsolatedDecodeError, match=r"crashed \(SIGABRT\): decoder says goodbye"):
        decode_isolated(lambda out: (os.write(2, b"decoder says goodbye\n"), os.abort()), 10, timeout=30)
    with pytest.raises(IsolatedDecodeError, match=r"did not finish within 1 s"):
        decode_isolated(lambda out: __import__("time").sleep(60), 10, timeout=1)
    with pytest.raises(IsolatedDecodeError, match=r"ValueError: bad chunk"):
        decode_isolated(lambda out: (_ for _ in ()).throw(ValueError("bad chunk")), 10, timeout=30)
    # the process is fine afterwards
    assert bytes(decode_isolated(lambda out: out.__setitem__(0, 7), 1, timeout=30)[:1]) == b"\x07"


def test_laz_decoder_abort_becomes_a_typed_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """What lazrs does on a corrupt chunk (abort) happens in the child; the caller gets an error."""
    import lazrs

    class Aborting:
        def __init__(self, *args: object) -> None:
            os.write(2, b"memory allocation of 32212254720 bytes failed\n")
            os.abort()

    monkeypatch.setattr(lazrs, "LasZipDecompressor", Aborting)
    with pytest.raises(
        CorruptFileError, match=r"LAZ decoder crashed \(SIGABRT\): memory allocation of 32212254720"
    ):
        read_cloud(DATA / "autzen_sub.laz")
    monkeypatch.undo()
    assert len(read_cloud(DATA / "autzen_sub.laz")) == 1100  # and this process still reads LAZ


# --------------------------------------------------------------------------- outputs that are not regular files


def _specials(d: Path) -> dict[str, Path]:
    out = {"fifo": d / "fifo.yaml", "dir": d / "dir.yaml"}
    os.mkfifo(out["fifo"])
    out["dir"].mkdir()
    sock = d / "sock.yaml"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(sock))
    s.close()
    out["socket"] = sock
    try:
        os.mknod(d / "null.yaml", stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a /dev/null of our own
        out["chardev"] = d / "null.yaml"
    except (PermissionError, OSError):
        pass  # not permitted here: the FIFO and socket cases still run
    return out


def _kind(path: Path) -> int:
    return stat.S_IFMT(os.lstat(path).st_mode)


def test_special_targets_are_refused_and_left_alone(tmp_path: Path) -> None:
    for name, path in _specials(tmp_path).items():
        before = _kind(path)
        with pytest.raises(OutputError, match="only regular files are replaced"):
            check_output_target(path)
        with pytest.raises(OutputError):
            atomic_write_bytes(path, b"x")
        assert _kind(path) == before, name
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_symlink_is_followed_not_replaced(tmp_path: Path) -> None:
    real = tmp_path / "real.yaml"
    real.write_bytes(b"old")
    link = tmp_path / "link.yaml"
    link.symlink_to(real)
    atomic_write_bytes(link, b"new")
    assert link.is_symlink() and real.read_bytes() == b"new"
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "to_pipe").symlink_to(tmp_path / "pipe")
    with pytest.raises(OutputError, match="FIFO"):
        atomic_write_bytes(tmp_path / "to_pipe", b"x")
    assert _kind(tmp_path / "pipe") == stat.S_IFIFO


def test_cli_refuses_special_outputs_with_exit_4(tmp_path: Path) -> None:
    runner = CliRunner()
    specials = _specials(tmp_path)
    for name, path in specials.items():
        before = _kind(path)
        res = runner.invoke(app, ["convert", str(DATA / "fastgicp_sub.pcd"), "-o", str(path), "--no-png"])
        assert res.exit_code == 4, (name, res.output)
        assert _kind(path) == before, name
        assert not (tmp_path / (path.stem + ".pgm")).exists(), name  # nothing written at all
    # an image target that is a FIFO: the yaml is regular, still nothing is written
    os.mkfifo(tmp_path / "m.pgm")
    res = runner.invoke(app, ["convert", str(DATA / "fastgicp_sub.pcd"), "-o", str(tmp_path / "m.yaml")])
    assert res.exit_code == 4 and not (tmp_path / "m.yaml").exists()


def test_cli_stdout_only_where_it_makes_sense(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["convert", str(DATA / "fastgicp_sub.pcd"), "-o", "-"])
    assert res.exit_code == 2 and "cannot hold a map" in res.output
    assert not Path("-").exists() and not Path("-.pgm").exists()
    res = runner.invoke(
        app,
        ["convert", str(DATA / "fastgicp_sub.pcd"), "-o", str(tmp_path / "m.yaml"), "-m", "fogg",
         "--clusters-out", "-", "--no-png"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)  # stdout holds the JSON alone; the summary went to stderr
    assert doc["method"] == "fogg" and isinstance(doc["clusters"], list)
    res = runner.invoke(
        app,
        ["convert", str(DATA / "fastgicp_sub.pcd"), "-o", str(tmp_path / "h.yaml"), "--clusters-out", "-"],
    )
    assert res.exit_code == 2 and "reports no clusters" in res.output
    assert not (tmp_path / "h.yaml").exists()


# --------------------------------------------------------------------------- read-only installs, unreadable inputs


@pytest.fixture
def other_user() -> object:
    """(work dir, environment, preexec) for a child that can write neither the install nor a HOME.

    As root the child runs as nobody (the source tree is not writable for it) in a world-readable
    work directory; otherwise the package is copied to a read-only directory and imported from there.
    """
    import tempfile

    work = Path(tempfile.mkdtemp(prefix="c2g-ro-"))
    work.chmod(0o755)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(work / "no-home")}
    demote = None
    if os.getuid() == 0:

        def demote() -> None:
            os.setgid(65534)
            os.setuid(65534)

    else:
        ro = work / "ro"
        shutil.copytree(
            ROOT / "src" / "cloud2grid", ro / "cloud2grid", ignore=shutil.ignore_patterns("__pycache__")
        )
        for p in sorted(ro.rglob("*"), reverse=True):
            p.chmod(0o555 if p.is_dir() else 0o444)
        ro.chmod(0o555)
        env["PYTHONPATH"] = str(ro)
    yield work, env, demote
    for p in work.rglob("*"):
        with __import__("contextlib").suppress(OSError):
            p.chmod(0o755 if p.is_dir() else 0o644)
    shutil.rmtree(work, ignore_errors=True)


def _run(code: str, env: dict[str, str], demote: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], env=env, preexec_fn=demote, capture_output=True, text=True,  # type: ignore[arg-type]
        timeout=900, cwd=cwd,
    )  # fmt: skip


def _convert_as_other_user(
    other_user: tuple[Path, dict[str, str], object], name: str, mode: int
) -> tuple[subprocess.CompletedProcess[str], Path]:
    """``cloud2grid convert`` run by the other user on a copy of a small PCD with permissions
    ``mode``, into a directory it may write; (the run, the map yaml path)."""
    work, env, demote = other_user
    src = work / name
    shutil.copy(DATA / "fastgicp_sub.pcd", src)
    src.chmod(mode)
    out = work / "out"
    out.mkdir()
    out.chmod(0o777)
    code = (
        "import sys; from cloud2grid.cli import app; "
        f"sys.argv = ['cloud2grid', 'convert', {str(src)!r}, '-o', {str(out / 'm.yaml')!r}]; app()"
    )
    return _run(code, env, demote, work), out / "m.yaml"


def test_read_only_install_without_home_still_converts(
    other_user: tuple[Path, dict[str, str], object],
) -> None:
    work, env, demote = other_user
    res, yaml_path = _convert_as_other_user(other_user, "in.pcd", 0o644)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "cannot cache function" not in res.stderr
    assert yaml_path.is_file() and yaml_path.with_suffix(".pgm").is_file()
    # where not even the temp directory is writable, caching is off and kernels still work
    probe = (
        "import tempfile; tempfile.tempdir = '/proc'; import numpy as np; "
        "from cloud2grid.kernels._cache import cache_mode; from cloud2grid.kernels.points import finite_rows; "
        "print(int(finite_rows(np.array([[0, 0, 0], [np.nan, 0, 0]], np.float32)).sum()), cache_mode())"
    )
    res = _run(probe, env, demote, work)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["1", "off"]


def test_unreadable_input_is_an_input_error(other_user: tuple[Path, dict[str, str], object]) -> None:
    res, _yaml = _convert_as_other_user(other_user, "secret.pcd", 0o000)
    assert res.returncode == 3, (res.returncode, res.stderr[-2000:])
    assert "permission denied" in res.stderr and "Traceback" not in res.stderr


def test_fifo_as_config_or_input_does_not_block(tmp_path: Path) -> None:
    fifo = tmp_path / "cfg.yaml"
    os.mkfifo(fifo)
    code = (
        "import sys; from cloud2grid.cli import app; "
        f"sys.argv = ['cloud2grid', 'convert', {str(DATA / 'fastgicp_sub.pcd')!r}, '-c', {str(fifo)!r}, "
        f"'-o', {str(tmp_path / 'm.yaml')!r}]; app()"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "not a regular file" in res.stderr, res.stderr
    pcd = tmp_path / "c.pcd"
    os.mkfifo(pcd)
    with pytest.raises(InputNotFoundError, match="not a regular file"):
        read_cloud(pcd)


def test_config_errors_stay_config_errors(tmp_path: Path) -> None:
    from cloud2grid.pipelines.config import load_config_file

    (tmp_path / "c.yaml").write_bytes(b"resolution: 0.1\x00\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config_file(tmp_path / "c.yaml")


def test_load_yaml_matches_safe_load_within_limits() -> None:
    import yaml

    from cloud2grid.core.safeyaml import YamlError, load_yaml

    text = "a: &x [1, 2.5, {b: c}]\nd: *x\ne: null\nf: 1e-05\n"
    assert load_yaml(text) == yaml.safe_load(text)
    assert load_yaml("") is None
    assert load_yaml("[" * 50 + "]" * 50) == yaml.safe_load("[" * 50 + "]" * 50)
    with pytest.raises(YamlError, match="nested deeper than 100 levels"):
        load_yaml("{a: " * 150 + "1" + "}" * 150)
    with pytest.raises(YamlError, match="unacceptable character"):
        load_yaml("a: \x00")


def test_pcd_compressed_fields_with_count_follow_pcl_layout(tmp_path: Path) -> None:
    """binary_compressed stores each field for all points in turn, a COUNT-k field's k values
    per point together (PCL's writer); the binary and compressed files must read the same."""
    import lzf

    n = 50
    rng = np.random.default_rng(0)
    xyz = rng.random((n, 3)).astype(np.float32)
    normal = rng.random((n, 3)).astype(np.float32)
    label = rng.integers(0, 9, n).astype(np.uint16)
    head = "VERSION 0.7\nFIELDS x y z normal label\nSIZE 4 4 4 4 2\nTYPE F F F F U\nCOUNT 1 1 1 3 1\n"
    head += f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
    rec = np.zeros(
        n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("normal", "<f4", (3,)), ("label", "<u2")]
    )
    rec["x"], rec["y"], rec["z"], rec["normal"], rec["label"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], normal, label
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + rec.tobytes())
    columns = b"".join(np.ascontiguousarray(rec[name]).tobytes() for name in rec.dtype.names)
    packed = lzf.compress(columns, len(columns) + 64)  # random floats do not shrink
    body = struct.pack("<II", len(packed), len(columns)) + packed
    (tmp_path / "c.pcd").write_bytes((head + "DATA binary_compressed\n").encode() + body)
    b = read_cloud(tmp_path / "b.pcd")
    c = read_cloud(tmp_path / "c.pcd")
    np.testing.assert_array_equal(b.xyz, xyz)
    np.testing.assert_array_equal(c.xyz, xyz)
    np.testing.assert_array_equal(c.fields["normal"], normal)
    np.testing.assert_array_equal(c.fields["label"], label)


def test_kernel_cache_is_keyed_on_every_kernel_source(tmp_path: Path) -> None:
    """A kernel inlines the kernels it calls from other modules, so its cache must go stale when
    any of them changes, not only its own file (a stale slope kernel binned with old arithmetic)."""
    import numpy as np

    from cloud2grid.kernels import _cache, points

    src = Path(_cache.__file__).parent
    for p in src.glob("*.py"):
        shutil.copy(p, tmp_path / p.name)
    before = _cache.kernel_digest(tmp_path)
    assert before == _cache.DIGEST
    (tmp_path / "binning.py").write_text((tmp_path / "binning.py").read_text() + "\n# changed\n")
    assert _cache.kernel_digest(tmp_path) != before
    points.finite_rows(np.zeros((2, 3), np.float32))  # compiled (or loaded) through our locator
    locator = points._finite_rows._cache._impl.locator
    assert type(locator).__name__ == "KernelsLocator"
    assert locator.get_source_stamp() == _cache.DIGEST
    assert points._finite_rows._cache.cache_path == str(_cache.cache_dir())
    assert _cache.DIGEST[:16] in str(_cache.cache_dir())
