"""Storage faults over real DDS: the bag folder not writable, the disk full, the recorder killed.

The recorder runs in a mount namespace of its own (``unshare -m``) on a small tmpfs: read-only
for "not writable" (we run as root, so file modes would not stop a write), 200 kB for "disk
full". When it has exited, the same shell copies what reached the tmpfs to the test's folder,
so the test can check what is readable (``gpc_ros.bag.recover``). Asserted: the other nodes keep
controlling (every sample stepped, u identical to the in-process run: the plant's credit wait
gives up after ``lockstep.credit_timeout_s`` and goes on), the recorder reports the error and
exits non-zero, and what reached the disk is recovered as a readable bag.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from ros_helpers import NodeProcess, ProcessGroup, observer, process_group, wait_until
from test_faults_ros import FaultRecording, _demo, _finished, launch

from gpc_ros.bag.io import read_bag
from gpc_ros.scenario.stack import build_stack, run_in_process

RECORDER = 'gpc_ros.nodes.recorder_node'
SAMPLES_FULL = 200
"""The 200 kB tmpfs fills at about sample 70; the plant runs max_ahead (40 here) samples
beyond the recorder's last credit before it waits (and gives up after credit_timeout_s)."""


def _mount_namespace_available() -> str:
    """'' when ``unshare -m`` with a tmpfs mount works here, else why not."""
    if os.geteuid() != 0 or shutil.which('unshare') is None:
        return 'needs root and unshare(1) for a private tmpfs mount'
    probe = subprocess.run(
        ['unshare', '-m', 'sh', '-c', 'mount -t tmpfs -o size=64k tmpfs /mnt'],
        capture_output=True,
        check=False,
    )
    return '' if probe.returncode == 0 else f'unshare -m/mount failed: {probe.stderr!r}'


SKIP = _mount_namespace_available()
pytestmark = pytest.mark.skipif(bool(SKIP), reason=SKIP or 'mount namespace available')


def start_recorder_on_tmpfs(
    group: ProcessGroup, params_file: Path, mount: Path, out: Path, *, options: str
) -> NodeProcess:
    """The recorder with ``bag_path`` = ``mount/bag`` on a tmpfs of ``options``; when it exits,
    the tmpfs content is copied to ``out`` (the exit code is the recorder's)."""
    mount.mkdir()
    out.mkdir()
    script = (
        'mount -t tmpfs -o "$1" tmpfs "$2" || exit 97; '
        '"$4" -m ' + RECORDER + ' --ros-args --params-file "$5" -p bag_path:="$2/bag" & '
        "pid=$!; trap 'kill -INT $pid' INT TERM; wait $pid; rc=$?; "
        'wait $pid 2>/dev/null; cp -a "$2/." "$3/"; exit $rc'
    )
    args = ['unshare', '-m', 'sh', '-c', script, 'sh', options, str(mount), str(out)]
    return group.start('recorder', [*args, sys.executable, str(params_file)])


def test_bag_folder_not_writable(ros_domain_id: int, tmp_path: Path) -> None:
    """A read-only bag folder: the recorder says so and exits 1 (no traceback)."""
    with process_group(ros_domain_id, tmp_path) as group:
        params = tmp_path / 'recorder.yaml'
        params.write_text("recorder:\n  ros__parameters:\n    topics: ['/clock', 'y']\n")
        recorder = start_recorder_on_tmpfs(
            group, params, tmp_path / 'mnt', tmp_path / 'out', options='ro,size=64k'
        )
        code = recorder.popen.wait(timeout=60)
        err = recorder.stderr_path.read_text(errors='replace')
    assert code == 1, recorder.output()
    assert 'RecorderNode: error:' in err and 'Read-only file system' in err, err
    assert 'Traceback' not in err, err


def _storage_run(
    ros_domain_id: int,
    tmp_path: Path,
    *,
    samples: int,
    options: str,
    kill_at: int | None,
    flush_period_s: float = 0.5,
) -> tuple[FaultRecording, dict[str, str], NodeProcess, Path, dict[str, dict[str, object]]]:
    params = _demo(samples)
    stack = build_stack(params)
    extra: dict[str, dict[str, object]] = {
        'plant': {
            'lockstep.timeout_s': 5.0,
            'lockstep.credit_timeout_s': 3.0,
            'lockstep.max_ahead': 40,
        },
        'recorder': {'topics': [*stack.topics, '/diagnostics'], 'flush_period_s': flush_period_s},
    }
    with observer(ros_domain_id) as obs, process_group(ros_domain_id, tmp_path) as group:
        rec = FaultRecording(obs)
        run = launch(group, params, tmp_path, extra=extra, recorder=True)
        recorder = start_recorder_on_tmpfs(
            group, run.params_file, tmp_path / 'mnt', tmp_path / 'out', options=options
        )
        if kill_at is not None:
            try:
                wait_until(lambda: len(rec.values['y']) >= kill_at, 60.0, f'sample {kill_at}')
            except BaseException:
                print(group.outputs())
                raise
            inner = [
                int(pid)
                for children in Path(f'/proc/{recorder.pid}/task').glob('*/children')
                for pid in children.read_text().split()
            ]
            for pid in inner:
                os.kill(pid, signal.SIGKILL)
        stats = _finished(rec, group, 120.0)
        recorder.popen.wait(timeout=60)
        group.stop_all()
    return rec, stats, recorder, tmp_path / 'out' / 'bag', params


def _loop_unaffected(
    rec: FaultRecording, stats: dict[str, str], params: dict[str, dict[str, object]]
) -> None:
    samples = round(float(str(params['scenario']['duration_s'])) / 8.0)
    assert int(stats['samples']) == samples
    assert stats['timeouts'] == '0'
    ref = run_in_process(build_stack(params))
    u = np.array(rec.values['u'][:samples])
    np.testing.assert_allclose(u, ref.u, rtol=0, atol=1e-9)  # control never changed
    # the plant reports the recorder's missing credit: a wait that gave up (more than
    # max_ahead samples behind) or the end of the run without the last sample written
    credit = [s for s in rec.statuses(': lockstep') if 'recorder/written' in s['message']]
    assert credit, 'the plant did not report the missing recorder credit'


def _recovered(bag: Path, tmp_path: Path) -> int:
    from gpc_ros.bag.recover import recover

    assert bag.exists(), f'nothing of the bag reached the disk: {list(bag.parent.iterdir())}'
    result = recover(bag, tmp_path / 'recovered')
    data = read_bag(result.out)
    return data.n_samples


def test_disk_full(ros_domain_id: int, tmp_path: Path) -> None:
    """A 200 kB tmpfs fills during the run: the recorder fails (exit 1, ENOSPC named, no
    traceback),
    the plant gives up waiting for its credit and the loop goes on unchanged; the part of the
    bag that reached the disk is recovered."""
    rec, stats, recorder, bag, params = _storage_run(
        ros_domain_id,
        tmp_path,
        samples=SAMPLES_FULL,
        options='size=200k',
        kill_at=None,
        flush_period_s=0.05,  # 0.5 s of the stack fill 200 kB before the first flush
    )
    err = recorder.stderr_path.read_text(errors='replace')
    assert recorder.popen.returncode not in (0, 97), recorder.output()
    assert 'No space left on device' in err, err
    assert 'RecorderNode: error: cannot write the bag' in err and 'Traceback' not in err, err
    _loop_unaffected(rec, stats, params)
    written = _recovered(bag, tmp_path)
    assert 0 < written < SAMPLES_FULL
    print(f'\ndisk full: {written} samples recovered of {SAMPLES_FULL}')


def test_recorder_killed(ros_domain_id: int, tmp_path: Path) -> None:
    """SIGKILL to the recorder at sample 80: the loop goes on unchanged; ``bag recover`` gets
    the samples up to about the last flush before the kill. flush_period_s 0.05: the stack runs
    80 samples in about 0.3 s, so with 0.5 s the last flush could come before sample 20."""
    rec, stats, recorder, bag, params = _storage_run(
        ros_domain_id, tmp_path, samples=160, options='size=64m', kill_at=80, flush_period_s=0.05
    )
    assert recorder.popen.returncode != 0
    _loop_unaffected(rec, stats, params)
    written = _recovered(bag, tmp_path)
    assert 20 <= written < 160, written
    print(f'\nrecorder killed at 80: {written} samples recovered')
