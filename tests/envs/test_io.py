"""envs._io: atomic writes leave either the old file or the whole new one, never a mix."""

import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from combrl.envs._io import atomic_path, atomic_write


def test_writes_text_bytes_and_through_a_callable(tmp_path):
    assert atomic_write(tmp_path / "a" / "b.txt", "héllo\n") == tmp_path / "a" / "b.txt"
    assert (tmp_path / "a" / "b.txt").read_text(encoding="utf-8") == "héllo\n"
    atomic_write(tmp_path / "c.bin", b"\x00\xff")
    assert (tmp_path / "c.bin").read_bytes() == b"\x00\xff"
    atomic_write(tmp_path / "d.csv", lambda h: h.write("x\r\ny\r\n"), newline="")
    assert (tmp_path / "d.csv").read_bytes() == b"x\r\ny\r\n"  # newline="" leaves line ends alone
    atomic_write(tmp_path / "e.bin", lambda h: h.write(b"\x01\x02"), binary=True)
    assert (tmp_path / "e.bin").read_bytes() == b"\x01\x02"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b.txt", "c.bin", "d.csv", "e.bin"]


def test_rejects_other_data(tmp_path):
    with pytest.raises(TypeError, match="str, bytes or a callable"):
        atomic_write(tmp_path / "x", 42)
    assert list(tmp_path.iterdir()) == []


def test_permissions_are_0644_for_a_new_file_and_kept_for_a_replaced_one(tmp_path):
    atomic_write(tmp_path / "new", "x")
    assert (tmp_path / "new").stat().st_mode & 0o777 == 0o644  # not mkstemp's private 0600
    (tmp_path / "old").write_text("x")
    os.chmod(tmp_path / "old", 0o640)
    atomic_write(tmp_path / "old", "y")
    assert (tmp_path / "old").stat().st_mode & 0o777 == 0o640


@pytest.mark.parametrize("form", ["callable", "atomic_path"])
def test_an_error_while_writing_keeps_the_old_file_and_leaves_no_temporary(tmp_path, form):
    target = tmp_path / "report.json"
    target.write_text("old")
    seen = []

    def failing(handle):
        handle.write("half of the new")
        handle.flush()
        seen.append(Path(handle.name))
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        if form == "callable":
            atomic_write(target, failing)
        else:
            with atomic_path(target, suffix=".json") as tmp:
                tmp.write_text("half of the new")
                seen.append(tmp)
                raise RuntimeError("disk on fire")
    assert target.read_text() == "old"
    assert seen and seen[0].parent == tmp_path and seen[0] != target  # it wrote beside the target
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_an_interrupt_also_cleans_up(tmp_path):
    def interrupted(handle):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "x", interrupted)
    assert list(tmp_path.iterdir()) == []


def test_temporary_names_are_unique_hidden_and_in_the_target_folder(tmp_path):
    names = []
    for _ in range(20):
        atomic_write(tmp_path / "out.txt", lambda h: names.append(h.name))
    assert len(set(names)) == 20
    for name in names:
        assert Path(name).parent == tmp_path and Path(name).name.startswith(".out.txt.tmp-")
    with atomic_path(tmp_path / "movie.mp4", suffix=".mp4") as tmp:
        assert tmp.name.startswith(".movie.mp4.tmp-") and tmp.suffix == ".mp4" and tmp.exists()
        tmp.write_bytes(b"frames")
    assert (tmp_path / "movie.mp4").read_bytes() == b"frames"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["movie.mp4", "out.txt"]


def _contents(k: int) -> bytes:
    """Large enough that one write is several syscalls, so that writers really interleave."""
    return bytes([65 + k]) * (2 << 20)


def test_concurrent_threads_never_produce_a_mixed_file(tmp_path):
    target = tmp_path / "shared.bin"
    writers, rounds = 4, 6
    errors: list[BaseException] = []
    stop = threading.Event()
    reads: list[bytes] = []

    def write(k):
        try:
            for _ in range(rounds):
                # Several handle writes per file: a shared temporary name would interleave them.
                atomic_write(target, lambda h: [h.write(_contents(k)[i::4]) for i in range(4)], binary=True)
        except BaseException as error:  # noqa: BLE001 - reported by the main thread
            errors.append(error)

    def read():
        while not stop.is_set():
            try:
                reads.append(target.read_bytes())
            except FileNotFoundError:
                pass

    reader = threading.Thread(target=read)
    reader.start()
    threads = [threading.Thread(target=write, args=(k,)) for k in range(writers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    reader.join()
    assert not errors, errors
    complete = {_contents(k) for k in range(writers)}
    assert target.read_bytes() in complete
    assert reads and all(r in complete for r in reads)  # a reader never saw a torn file either
    assert [p.name for p in tmp_path.iterdir()] == ["shared.bin"]


def test_concurrent_processes_never_produce_a_mixed_file(tmp_path):
    target = tmp_path / "shared.txt"
    script = textwrap.dedent("""
        import sys
        from combrl.envs._io import atomic_write
        k, target = int(sys.argv[1]), sys.argv[2]
        for _ in range(10):
            atomic_write(target, chr(65 + k) * (1 << 20))
    """)
    root = Path(__file__).resolve().parents[2]
    procs = [subprocess.Popen([sys.executable, "-c", script, str(k), str(target)], cwd=root) for k in range(3)]
    while any(p.poll() is None for p in procs):
        try:
            text = target.read_text()
        except FileNotFoundError:
            continue
        assert text in {chr(65 + k) * (1 << 20) for k in range(3)}
    assert [p.wait() for p in procs] == [0, 0, 0]
    assert target.read_text() in {chr(65 + k) * (1 << 20) for k in range(3)}
    assert [p.name for p in tmp_path.iterdir()] == ["shared.txt"]
