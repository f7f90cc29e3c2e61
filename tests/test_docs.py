"""The documentation stays true to the code: the generated parameter reference is current,
and every relative link of the README and docs/ points at a file of the repository."""

import pathlib
import re

from tools import gen_param_docs

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_parameters_md_is_generated_from_the_current_specs():
    assert (ROOT / 'docs' / 'parameters.md').read_text(encoding='utf-8') == \
        gen_param_docs.render(), 'docs/parameters.md is stale: run python tools/gen_param_docs.py'


def test_every_spec_appears_in_the_parameter_reference():
    from triflex_agents.specs import RELAY_SPECS
    from triflex_sim.recorder_specs import RECORDER_SPECS
    from triflex_sim.specs import NODE_SPECS
    text = (ROOT / 'docs' / 'parameters.md').read_text(encoding='utf-8')
    for node, specs in [*NODE_SPECS.items(), ('recorder', RECORDER_SPECS),
                        ('relay', RELAY_SPECS)]:
        section = text.split(f'\n## {node}', 1)[1].split('\n## ', 1)[0]
        for s in specs:
            assert f'| `{s.name}` |' in section, (node, s.name)


def test_relative_links_point_at_files_of_the_repository():
    pages = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
    broken = []
    for page in pages:
        for target in re.findall(r'\]\(([^)#\s]+)(?:#[^)]*)?\)', page.read_text(encoding='utf-8')):
            if '://' in target or target.startswith('mailto:'):
                continue
            if not (page.parent / target).exists():
                broken.append(f'{page.relative_to(ROOT)} -> {target}')
    assert not broken, broken


#: What a file outside the repository is named by (built so this file does not name them).
NEEDLES = ('NOTES' + '.md', '..' + '/shared')


def test_nothing_points_outside_the_repository():
    """No file of the project refers to the steering repository's notes or shared folder
    (.ci/run alone may install the ros2 CLI from the shared folder beside the clone)."""
    hits = []
    for path in ROOT.rglob('*'):
        rel = path.relative_to(ROOT)
        if (not path.is_file() or rel.parts[0] in ('.git', '.venv', '.ci')
                or rel.parts[:2] in (('ros_ws', 'build'), ('ros_ws', 'install'), ('ros_ws', 'log'))
                or rel.parts[0] == 'runs' or path.suffix in ('.png', '.pyc', '.csv', '.json')
                or '.pytest_cache' in rel.parts or '__pycache__' in rel.parts):
            continue
        text = path.read_text(encoding='utf-8', errors='replace')
        for needle in NEEDLES:
            if needle in text:
                hits.append(f'{rel}: {needle}')
    assert not hits, hits
