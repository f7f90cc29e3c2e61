"""Output that cannot be written: a run folder that fills up, hits a file size limit, or
cannot be created or written at all (docs/faults.md).

The monitor cuts its CSV back to the last whole row, says once what failed, writes its
summary in the room it kept (triflex_core/csvlog.py), and ends with status 3; the launcher
stops the other nodes and scripts/run.sh exits 3 with the reason on one line.  A folder
that cannot be created or written is refused at the monitor's start (status 2).

The real cases: a 96 KiB tmpfs in a private mount namespace (root only), ``ulimit -f``
(any user), a folder under a regular file, a read-only tmpfs (root only).  The writer's
whole-line guarantee is also checked on its own, under a file size limit.
"""

import csv
import errno
import json
import os
import pathlib
import resource
import shutil
import subprocess
import sys
import textwrap
import time

import pytest
import yaml

from triflex_bringup import processes as launch, run
from tools.paths import ROOT
from triflex_core.csvlog import OUTPUT_FAILED, LineFile, Reserve
from triflex_core.metrics import COLUMNS

pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]

RUN_SH = ROOT / 'scripts' / 'run.sh'
#: The tmpfs of the full-device run, bytes (the brief's 96 KiB).
TMPFS_BYTES = 96 * 1024


def long_scenario(path):
    """A lockstep flexible run (eq. 3flex) of 100 s simulated that never converges early:
    10000 rows, about 2.2 MB of CSV, far more than the tmpfs holds."""
    doc = {
        '/**': {'ros__parameters': {'d1': 30.0, 'd2': 10.0}},
        '/**/simulator': {'ros__parameters': {
            'dt': 0.01, 'initial_positions': [-20.0, 10.0, 0.0, 0.0, 5.0, 12.0]}},
        '/**/agent2': {'ros__parameters': {'law': 'flexible'}},
        '/**/monitor': {'ros__parameters': {
            'scenario': 'fill', 'hold_time': 1e6, 'max_time': 100.0, 'log_period': 0.0}},
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def alive(pid):
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False


def script_env():
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)          # the script picks a free one
    return env


def need_mount_namespace(tmp_path):
    """Skip unless this process can mount a tmpfs in a private mount namespace."""
    if os.geteuid() != 0:
        pytest.skip('needs root: mounting a tmpfs')
    for tool in ('unshare', 'mount'):
        if shutil.which(tool) is None:
            pytest.skip(f'needs {tool}')
    probe = tmp_path / 'probe'
    probe.mkdir()
    proc = subprocess.run(['unshare', '--mount', '--propagation', 'private', 'sh', '-c',
                           f'mount -t tmpfs -o size=16k tmpfs {probe}'],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=30)
    if proc.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs in a mount namespace: {proc.stdout.strip()}')


def check_whole_csv(path):
    """Every line of the CSV ``path`` is whole; its data rows."""
    text = pathlib.Path(path).read_text()
    assert text.endswith('\n'), f'{path} ends in half a line: {text[-80:]!r}'
    with open(path, newline='') as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert all(len(r) == len(COLUMNS) for r in rows), 'a row without all its columns'
    for r in rows[1:]:
        list(map(float, r))                       # every field a whole number
    return rows[1:]


def check_stopped(run_dir):
    pids = {line.split()[1]: int(line.split()[0])
            for line in (run_dir / 'pids').read_text().splitlines()}
    assert sorted(pids) == sorted(launch.ROLES)
    assert not [name for name, pid in pids.items() if alive(pid)], 'nodes left running'


def test_a_full_tmpfs_ends_the_run_with_whole_rows_and_the_reason(tmp_path):
    """A 96 KiB tmpfs as the run folder's device: the CSV fills it within a few
    seconds of the run.  run.sh exits 3 with the reason on one line, the CSV keeps
    only whole rows, the summary (written in the room kept for it) says what failed,
    and no node is left running."""
    need_mount_namespace(tmp_path)
    scenario = long_scenario(tmp_path / 'fill.yaml')
    dev, copy = tmp_path / 'dev', tmp_path / 'copy'
    dev.mkdir()
    # The mount lives as long as the namespace: what run.sh left is copied out (and the
    # device's use noted) before the shell ends.
    script = (f'mount -t tmpfs -o size={TMPFS_BYTES // 1024}k tmpfs {dev} || exit 99\n'
              f'{RUN_SH} {scenario} --out {dev}/run --timeout 120 --no-bag\n'
              'status=$?\n'
              f'df -B1 --output=size,used {dev} | tail -1 > {tmp_path}/df\n'
              f'cp -a {dev}/run {copy}\n'
              'exit $status\n')
    t0 = time.monotonic()
    proc = subprocess.run(['unshare', '--mount', '--propagation', 'private', 'sh', '-c', script],
                          env=script_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, timeout=170)
    wall = time.monotonic() - t0
    out = proc.stdout
    assert proc.returncode == OUTPUT_FAILED, out
    rows = check_whole_csv(copy / 'metrics.csv')
    errors = [line for line in out.splitlines() if line.startswith('[triflex] error')]
    assert errors == ['[triflex] error: the monitor could not write metrics.csv: '
                      f'[Errno 28] No space left on device (in {dev}/run; the {len(rows)} '
                      'rows before it are whole; stopping the run)'], out
    assert 'Traceback' not in out
    t = [float(r[0]) for r in rows]
    assert len(rows) > 50 and all(b > a for a, b in zip(t, t[1:]))
    assert t[-1] < 100.0 - 1e-9                  # the run was cut short by the device
    monitor_log = (copy / 'monitor.log').read_text()
    assert monitor_log.count('could not write') == 1, monitor_log      # reported once
    summary = json.loads((copy / 'summary.json').read_text())
    assert summary['output_error']['errno'] == errno.ENOSPC
    assert summary['output_error']['file'] == f'{dev}/run/metrics.csv'
    assert summary['samples'] == len(rows) and summary['t_end'] == t[-1]
    assert not summary['converged']
    assert not list(copy.glob('.*.reserve')), 'the reserve was left behind'
    assert not (copy / 'formation.png').exists()
    check_stopped(copy)

    size, used = map(int, (tmp_path / 'df').read_text().split())
    csv_bytes = (copy / 'metrics.csv').stat().st_size
    assert size == TMPFS_BYTES and csv_bytes < size
    print(f'\nfull tmpfs: {len(rows)} rows (t = 0 .. {t[-1]:.2f} s) in {csv_bytes} B of CSV; '
          f'tmpfs {size} B, {used} B used at the end; exit status {proc.returncode}; '
          f'run.sh wall {wall:.1f} s')


def test_a_file_size_limit_ends_the_run_with_whole_rows(tmp_path):
    """``ulimit -f 64``: no file of the run may pass 64 KiB.  The row that crosses the
    limit is written in part (the kernel writes up to the limit), undone, and the run
    ends as on a full device: exit 3, the reason (EFBIG) on one line, whole rows."""
    scenario = long_scenario(tmp_path / 'fill.yaml')
    out_dir = tmp_path / 'run'
    limit = 64 * 1024
    t0 = time.monotonic()
    proc = subprocess.run(
        ['bash', '-c', f'ulimit -f {limit // 1024} && exec {RUN_SH} {scenario} --no-bag '
         f'--out {out_dir} --timeout 120'],
        env=script_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        timeout=170)
    wall = time.monotonic() - t0
    assert proc.returncode == OUTPUT_FAILED, proc.stdout
    rows = check_whole_csv(out_dir / 'metrics.csv')
    errors = [line for line in proc.stdout.splitlines() if line.startswith('[triflex] error')]
    assert errors == ['[triflex] error: the monitor could not write metrics.csv: '
                      f'[Errno 27] File too large (in {out_dir}; the {len(rows)} rows before it '
                      'are whole; stopping the run)'], proc.stdout
    csv_bytes = (out_dir / 'metrics.csv').stat().st_size
    row_bytes = max(len(','.join(r)) + 1 for r in rows)
    assert limit - row_bytes < csv_bytes <= limit    # full up to the row that did not fit
    summary = json.loads((out_dir / 'summary.json').read_text())
    assert summary['output_error']['errno'] == errno.EFBIG and summary['samples'] == len(rows)
    check_stopped(out_dir)
    print(f'\nulimit -f {limit // 1024}: {len(rows)} rows in {csv_bytes} B of CSV; '
          f'exit status {proc.returncode}; run.sh wall {wall:.1f} s')


def monitor_params(path):
    path.write_text(yaml.safe_dump({'/**/monitor': {'ros__parameters': {'d1': 30.0}}}))
    return path


def test_the_monitor_refuses_a_folder_it_cannot_create_at_once(tmp_path):
    """output_dir under a regular file: the monitor exits 2 with the reason at once
    (it waits for no one), creates nothing, and the launcher's report of the run
    (what run.sh prints) is that reason on one line."""
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a folder\n')
    with launch.Graph(monitor_params(tmp_path / 'p.yaml'), tmp_path / 'logs',
                      out=blocker / 'run') as graph:
        t0 = time.monotonic()
        graph.start('monitor')
        status = graph.wait('monitor', timeout=30)
        took = time.monotonic() - t0
        log = graph.log('monitor')
        report = run.monitor_failure(graph, status, None)    # no folder, no summary
    reason = (f"cannot start: output_dir '{blocker}/run' cannot be created or written: "
              f"[Errno 20] Not a directory: '{blocker}/run'")
    assert status == 2, log
    assert reason in log, log
    assert report == f'the monitor {reason}'
    assert 'Traceback' not in log
    assert took < 15.0
    assert blocker.read_text() == 'not a folder\n'
    print(f'\noutput_dir under a file: status {status} after {took:.2f} s')


def test_the_monitor_refuses_a_read_only_folder_at_once(tmp_path):
    """A read-only tmpfs (root ignores permission bits, not a read-only mount):
    status 2, the OS error named."""
    need_mount_namespace(tmp_path)
    ro = tmp_path / 'ro'
    ro.mkdir()
    argv = launch.node_command('monitor', [monitor_params(tmp_path / 'p.yaml')], output_dir=ro)
    script = f'mount -t tmpfs -o ro,size=16k tmpfs {ro} || exit 99\nexec "$@"'
    env = launch.environment(ros_log_dir=tmp_path / 'ros_log')
    t0 = time.monotonic()
    proc = subprocess.run(['unshare', '--mount', '--propagation', 'private', 'sh', '-c', script,
                           'sh', *argv], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=60)
    took = time.monotonic() - t0
    assert proc.returncode == 2, proc.stdout
    assert (f"cannot start: output_dir '{ro}' cannot be created or written: "
            f"[Errno 30] Read-only file system: '{ro}/metrics.csv'") in proc.stdout
    assert took < 15.0
    print(f'\nread-only output_dir: status {proc.returncode} after {took:.2f} s')


# -- the writer on its own ---------------------------------------------------------------

WRITER = textwrap.dedent('''
    import json, sys
    from triflex_core.csvlog import LineFile
    f = LineFile(sys.argv[1], header='t,x')
    written = ['t,x']
    try:
        for k in range(100000):
            line = f'{k},' + 'x' * (k % 37)
            f.write_line(line)
            written.append(line)
    except OSError as exc:
        print(json.dumps({'errno': exc.errno, 'size': f.size, 'lines': f.lines,
                          'intact': f.intact, 'closed': f.closed, 'written': written}))
        try:
            f.write_line('more')
        except ValueError as refused:
            print(json.dumps({'refused': str(refused)}))
''')


def limited(nbytes):
    """preexec_fn: a file size limit of ``nbytes`` for the child (Python ignores SIGXFSZ,
    so a write past it fails with EFBIG; the write that crosses it is cut short)."""
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))


def test_line_file_undoes_a_partial_write_and_keeps_whole_lines(tmp_path):
    path = tmp_path / 'rows.csv'
    limit = 10000
    proc = subprocess.run([sys.executable, '-c', WRITER, str(path)], preexec_fn=limited(limit),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    report, refusal = (json.loads(line) for line in proc.stdout.splitlines())
    assert report['errno'] == errno.EFBIG and report['intact'] and report['closed']
    text = path.read_text()
    expected = ''.join(line + '\n' for line in report['written'])
    assert text == expected                     # exactly the whole lines, nothing after
    assert len(text) == report['size'] and report['lines'] == len(report['written'])
    next_line = f"{len(report['written']) - 1},{'x' * ((len(report['written']) - 1) % 37)}\n"
    assert len(text) < limit < len(text) + len(next_line)   # that row was written in part
    assert 'closed after a failed write' in refusal['refused']


def test_line_file_never_overwrites_and_leaves_nothing_when_the_header_fails(tmp_path):
    a = LineFile.create_numbered(str(tmp_path / 'new'), 'metrics', header='t')
    b = LineFile.create_numbered(str(tmp_path / 'new'), 'metrics', header='t')
    a.write_line('1.0')
    a.close()
    b.close()
    names = (pathlib.Path(a.path).name, pathlib.Path(b.path).name)
    assert names == ('metrics.csv', 'metrics-1.csv')
    assert pathlib.Path(a.path).read_text() == 't\n1.0\n'
    with pytest.raises(ValueError):
        a.write_line('2.0')
    with pytest.raises(ValueError):
        LineFile(str(tmp_path / 'x.csv')).write_line('two\nlines')

    code = ('import sys\nfrom triflex_core.csvlog import LineFile, write_whole\n'
            'try:\n    LineFile(sys.argv[1], header="h" * 5000)\n'
            'except OSError as exc:\n    print(exc.errno)\n'
            'try:\n    write_whole(sys.argv[2], "y" * 5000)\n'
            'except OSError as exc:\n    print(exc.errno)\n')
    summary = tmp_path / 'summary.json'
    summary.write_text('{"old": true}\n')
    proc = subprocess.run([sys.executable, '-c', code, str(tmp_path / 'h.csv'), str(summary)],
                          preexec_fn=limited(1000), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=60)
    assert proc.stdout.split() == [str(errno.EFBIG)] * 2, proc.stderr
    assert not (tmp_path / 'h.csv').exists()
    assert summary.read_text() == '{"old": true}\n'           # whole or unchanged
    assert not (tmp_path / 'summary.json.tmp').exists()


@pytest.mark.pure
def test_reserve_holds_its_space_until_released(tmp_path):
    r = Reserve(str(tmp_path / '.r'), 16384)
    st = os.stat(r.path)
    assert st.st_size == 16384 and st.st_blocks * 512 >= 16384
    assert r.release() and not os.path.exists(r.path)
    assert not r.release()
