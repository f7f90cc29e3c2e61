"""The documentation stays true to the code: the generated parameter reference is current,
and every relative link of the README and docs/ points at a file of the repository."""

import pytest
import pathlib
import re

from tools import gen_param_docs

pytestmark = pytest.mark.pure

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_parameters_md_is_generated_from_the_current_specs():
    assert (ROOT / 'docs' / 'parameters.md').read_text(encoding='utf-8') == \
        gen_param_docs.render(), 'docs/parameters.md is stale: run python tools/gen_param_docs.py'


def test_every_spec_appears_in_the_parameter_reference():
    from triflex_core.specs.agent import RELAY_SPECS
    from triflex_core.specs.recorder import RECORDER_SPECS
    from triflex_core.specs.simulator import NODE_SPECS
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


def _code_map():
    """The modules the code map of docs/architecture.md lists: ``{folder: [module, ...]}``,
    a folder being a package's module folder or ``tools`` (each table's first cells)."""
    text = (ROOT / 'docs' / 'architecture.md').read_text(encoding='utf-8')
    section = text.split('\n## The code\n', 1)[1].split('\n## ', 1)[0]
    listed, folder = {}, None
    for line in section.splitlines():
        where = re.match(r'^`((?:ros_ws/src/\w+/\w+|tools))/`', line)
        if where:
            folder = where.group(1)
            listed.setdefault(folder, [])
        elif line.startswith('| `') and folder is not None:
            listed[folder].append(line.split('`')[1])
    return listed


def test_the_code_map_lists_every_module_once_and_none_that_is_gone():
    listed = _code_map()
    packages = sorted(p.name for p in (ROOT / 'ros_ws' / 'src').iterdir()
                      if (p / 'package.xml').is_file())
    assert sorted(f.split('/')[2] for f in listed if f != 'tools') == packages
    for folder, modules in listed.items():
        assert len(modules) == len(set(modules)), (folder, modules)
        base = ROOT / folder
        if folder == 'tools':       # a sub-package (benchmark/) counts as one entry
            have = {p.name + ('/' if p.is_dir() else '') for p in base.iterdir()
                    if p.suffix == '.py' and p.name != '__init__.py'
                    or (p / '__init__.py').is_file()}
        else:
            have = {str(p.relative_to(base)) for p in base.rglob('*.py')
                    if p.name != '__init__.py'}
        assert set(modules) == have, (folder, sorted(set(modules) ^ have))
