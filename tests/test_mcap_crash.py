"""A headless MCAP recording killed with SIGKILL: at most 1 s lost, and the file still reads
with the official `mcap` reader (and replays)."""
import os
import re
import signal
import subprocess
import sys
import time

from mcap.reader import NonSeekingReader

from app.main import main

PROGRESS = re.compile(r"mirrorscan:\s+([0-9.]+)/")


def test_sigkill_loses_at_most_a_second(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.main",
            "--headless",
            "--link",
            "sim://demo",
            "--seed",
            "4",
            "--duration",
            "60",
            "--speed",
            "1",
            "--record",
            str(path),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        clock = 0.0
        # progress lines: the link clock, once a wall second (speed 1 = real time)
        while clock < 3.0:
            line = proc.stderr.readline()
            assert line, "the recording ended early"
            match = PROGRESS.search(line)
            if match:
                clock = float(match.group(1))
        read_at = time.monotonic()
        time.sleep(0.3)  # anywhere between two flushes
        os.kill(proc.pid, signal.SIGKILL)
        clock_at_kill = clock + (time.monotonic() - read_at)   # an upper bound
    finally:
        proc.kill()
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    last = 0
    with open(path, "rb") as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if channel.topic.endswith("/link/rx"):
                    last = max(last, message.log_time)
        except Exception as exc:  # the unfinished chunk the kill left behind
            assert "CHUNK" in str(exc) or "EndOfFile" in type(exc).__name__, exc
    assert clock_at_kill - last / 1e9 <= 1.0, (clock_at_kill, last / 1e9)
    # the replay plays what was saved and says the tail was damaged (exit 3)
    assert main(["--headless", "--link", f"replay://{path}", "--speed", "max"]) == 3
