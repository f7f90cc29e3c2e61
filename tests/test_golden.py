"""The paper's three agents run as they did before formations of any size.

Every shipped three-agent scenario's CSV was recorded with ``scripts/run.sh SCENARIO
--no-bag`` at commit 88c2c7e (the last commit before the N-agent nodes), and its SHA-256
kept here: of the whole file, and of its first 1002 lines (the header and t = 0 .. 10 s,
1001 samples).  The suite runs each scenario's first 10 s of simulated time through the five
real nodes (lockstep, one process, the scenario's own frames, noise and biases) and
compares the bytes of those lines; ``flexible`` converges at 5.68 s, so its whole CSV is
compared.  Set ``TRIFLEX_GOLDEN_FULL=1`` to run every scenario to its end through
``scripts/run.sh`` and compare the whole files (about 2 minutes; done for the note of the
N-agent work).
"""

import hashlib
import os
import subprocess

import pytest

from conftest import ROOT

pytestmark = [pytest.mark.graph, pytest.mark.timeout(300)]

#: scenario -> (SHA-256 of the first 1002 lines, of the whole CSV, lines in the whole CSV)
GOLDEN = {
    'bias_drift': ('c4d7975c7fbf925ebd9cb175cdc61564729d0568a9654dabbcaf87e6648cac57',
                   '14ad3323a050fcfe467697f35c10b68e7e4124a11ff92812a505a46a64f8c801', 25020),
    'fig2_collinear': ('c14f4724bd82051dd55f0e338ad9a2f7dc1b952e716c0994e8bce08e89ccd7e0',
                       'c0f8650f0db3bf1dc6f0d0f9d8da772f8cfb844cd793abda8ca1678d87bdc3bf', 6511),
    'fig3_travelling': ('391ce6058616139e8e091f733eb2ebd5d089b57671dbb3fff0e5a98317139d55',
                        '7ebf16d650611a5b55f25b22604cbfef8620c772d88068155c4ac2b690248594',
                        15718),
    'fig4_triangle': ('aa54caec68bb0504a504004b9ab76f1b08ad279808a38efbfb744e8c197b3f17',
                      '7138465f0dafa0136358049f62dc5ec94811bf9e42d6d2bdae7ff8dd8690a291', 9752),
    'flexible': ('177d47fa00765dba8d330b7ea6a71f0dcacc2c85e71e1ac7c4acf878413e48eb',
                 '177d47fa00765dba8d330b7ea6a71f0dcacc2c85e71e1ac7c4acf878413e48eb', 570),
    'noisy_triangle': ('f70b7e6e4cc41b49b359fb9136bb2f88b56cef7ab90aa10204b22bf8e2599654',
                       'ba458637890bd1a3978a0c5d559ce7db2d295b4aefd389cc27d94689e0aef89a', 6643),
}
PREFIX_LINES = 1002


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _prefix(data: bytes, lines: int) -> bytes:
    return b''.join(data.splitlines(keepends=True)[:lines])


@pytest.mark.parametrize('name', sorted(GOLDEN))
def test_the_first_ten_seconds_are_the_bytes_recorded_before(formation, tmp_path, name):
    prefix, whole, count = GOLDEN[name]
    f = formation(name, monitor={'output_dir': str(tmp_path), 'max_time': 10.0})
    data = open(f.run(timeout_sec=120)['csv'], 'rb').read()
    lines = min(PREFIX_LINES, count)
    got = data.count(b'\n')
    assert got >= lines, f'{name}: only {got} lines'
    assert _digest(_prefix(data, lines)) == prefix, \
        f'{name}: the first {lines} lines of the CSV differ from the recorded run'
    if count <= PREFIX_LINES:
        assert _digest(data) == whole


@pytest.mark.skipif(os.environ.get('TRIFLEX_GOLDEN_FULL') != '1',
                    reason='whole runs through scripts/run.sh: set TRIFLEX_GOLDEN_FULL=1')
@pytest.mark.processes
@pytest.mark.parametrize('name', sorted(GOLDEN))
def test_whole_runs_are_the_bytes_recorded_before(tmp_path, name):
    out = tmp_path / 'run'
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), name, '--no-bag', '--out',
                           str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, timeout=280)
    assert proc.returncode == 0, proc.stdout[-2000:]
    data = (out / 'metrics.csv').read_bytes()
    assert (_digest(data), data.count(b'\n')) == GOLDEN[name][1:]
