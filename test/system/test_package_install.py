"""Packaging tests: the ament_python layout colcon installs, and the venv install.

These run with the virtual environment's Python (``make test``). colcon is a
pinned requirement, so a missing ``colcon`` is a failure, not a skip.

The clean-venv test installs the ROS wheels and then ``pip install .`` into a
new virtual environment (no system site packages), with requirements.txt's
pins as constraints, from a wheelhouse under the test venv filled once from
the registry per requirements.txt + INSTALL_REQUIRES (pip's HTTP cache keeps
nothing here). ``make wheelhouse`` fills it (.ci/run does, before the tests'
network namespace, where the registry is out of reach); with the registry at
hand the test fills it itself. Filling fetches ~200 MB (minutes); later runs
install from it offline (about 30 s of CPU).
"""

import ast
import hashlib
import importlib.metadata
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
PKG = 'catheter_control'
MARKER = Path('share', 'ament_index', 'resource_index', 'packages', PKG)
WHEELHOUSE = Path(sys.prefix) / '.test-wheelhouse'
# Python 3.14's standard library (the recorder falls back to backports.zstd before it).
NEWER_STDLIB = {'compression'}
# Required, not imported: mcap's writer compresses the recorder's --reindex chunks with it.
USED_THROUGH_ANOTHER = {'zstandard'}

# Never copied into the colcon source space.
_IGNORED = (
    '.venv',
    '.git',
    'build',
    'install',
    'log',
    '__pycache__',
    '*.egg-info',
    '.hypothesis',
    '.pytest_cache',
    '*.pyc',
)


def _env(**extra):
    """Environment for child processes: loopback-only discovery, a domain id."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    env.update(extra)
    return env


def _run(cmd, timeout, **kwargs):
    kwargs.setdefault('env', _env())
    return subprocess.run(
        [str(c) for c in cmd],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=timeout,
        **kwargs,
    )


def _copy_sources(dest):
    """Copy the package sources (as git tracks them, plus untracked new files)."""
    files = None
    if shutil.which('git') and (REPO / '.git').exists():
        proc = subprocess.run(
            ['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        if proc.returncode == 0:
            files = [f for f in proc.stdout.decode().split('\0') if f]
    if files:
        for rel in files:
            src = REPO / rel
            if not src.is_file():  # deleted in the work tree but still in the index
                continue
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
    else:
        shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(*_IGNORED))
    # setup.py globs these directories; they may hold no tracked file yet.
    for d in ('config', 'launch', 'resource'):
        (dest / d).mkdir(exist_ok=True)


def test_colcon_build_installs_ament_layout(tmp_path):
    colcon = BIN / 'colcon'
    assert (
        colcon.is_file()
    ), f'{colcon} is missing: colcon-core/colcon-ros are pinned in requirements.txt'
    _copy_sources(tmp_path / 'src' / PKG)

    # --packages-select: colcon-package-selection; install/setup.bash: colcon-bash (both pinned)
    proc = _run(
        [
            colcon,
            'build',
            '--base-paths',
            'src',
            '--build-base',
            'build',
            '--install-base',
            'install',
            '--packages-select',
            PKG,
            '--event-handlers',
            'console_direct+',
        ],
        timeout=300,
        cwd=tmp_path,
        env=_env(COLCON_HOME=str(tmp_path / 'colcon_home')),
    )
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout}'

    prefix = tmp_path / 'install' / PKG
    for exe in ('catheter_model', 'catheter_demo'):
        path = prefix / 'lib' / PKG / exe
        assert path.is_file(), f'{path} not installed'
        assert os.access(path, os.X_OK), f'{path} is not executable'
    assert (prefix / MARKER).is_file()
    share = prefix / 'share' / PKG
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'catheter.yaml').is_file()
    assert (share / 'launch').is_dir()
    setup_bash = tmp_path / 'install' / 'setup.bash'
    assert setup_bash.is_file(), f'{setup_bash} not generated (colcon-bash)'
    env = _env()
    env.pop('AMENT_PREFIX_PATH', None)
    proc = _run(
        ['bash', '-c', f'source {setup_bash} && echo "$AMENT_PREFIX_PATH"'], timeout=60, env=env
    )
    assert proc.returncode == 0 and str(prefix) in proc.stdout, proc.stdout
    # every config/launch file of the source tree is installed
    for d in ('config', 'launch'):
        for f in (REPO / d).iterdir():
            if f.is_file():
                assert (share / d / f.name).is_file(), f'{d}/{f.name} not installed'


def test_share_directory_found_in_venv():
    env = _env()
    env.pop('AMENT_PREFIX_PATH', None)
    code = (
        'import catheter_control\n'
        'from ament_index_python.packages import get_package_share_directory\n'
        "print(get_package_share_directory('catheter_control'))\n"
    )
    # run outside the repository so the *installed* package is imported
    proc = _run([sys.executable, '-c', code], timeout=60, env=env, cwd=Path(sys.prefix))
    assert proc.returncode == 0, proc.stdout
    share = Path(proc.stdout.strip().splitlines()[-1])
    assert share.is_dir(), proc.stdout
    assert (share / 'config' / 'catheter.yaml').is_file()
    assert (share / 'package.xml').is_file()


@pytest.mark.parametrize('script', ['catheter_model', 'catheter_demo'])
def test_console_scripts_on_path(script):
    exe = BIN / script
    assert exe.is_file(), f'{exe} missing: run `make venv`'
    proc = _run([exe, '--help'], timeout=120, cwd=Path(sys.prefix))
    assert proc.returncode == 0, proc.stdout


def test_launch_file_compiles_and_names_the_suite():
    """No ``launch`` package here (PyPI wheels): check the file parses, starts the launcher's nodes
    (its NODES),
    checks its arguments with the launcher's own ``suite_arguments`` and evaluates nothing as
    Python."""
    import ast

    source = (REPO / 'launch' / 'sim.launch.py').read_text()
    tree = ast.parse(source)
    names = {
        n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
    }
    imported = {
        (n.module, a.name)
        for n in ast.walk(tree)
        if isinstance(n, ast.ImportFrom)
        for a in n.names
    }
    assert ('catheter_control.tools.launcher', 'NODES') in imported
    assert ('catheter_control.tools.launcher', 'suite_arguments') in imported
    assert ('launch_ros.actions', 'LifecycleNode') in imported  # the managed drive
    assert 'bag_recorder' in names
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | {
        n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
    }
    assert not {'PythonExpression', 'eval', 'exec'} & used  # arguments are text, never evaluated
    assert any(
        isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
        for n in tree.body
    )


# ------------------------------------------------------------------ install_requires and pip
# install .
def _setup_lists():
    """INSTALL_REQUIRES and the console script names, read from setup.py's source."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    requires = next(
        ast.literal_eval(n.value)
        for n in tree.body
        if isinstance(n, ast.Assign) and getattr(n.targets[0], 'id', None) == 'INSTALL_REQUIRES'
    )
    scripts = next(
        ast.literal_eval(v)
        for n in ast.walk(tree)
        if isinstance(n, ast.Dict)
        for k, v in zip(n.keys, n.values)
        if getattr(k, 'value', None) == 'console_scripts'
    )
    return requires, [entry.split('=')[0].strip() for entry in scripts]


def _canonical(name):
    return name.lower().replace('_', '-').replace('.', '-')


def _requirement_name(spec):
    for stop in '<>=!~;[ ':
        spec = spec.split(stop)[0]
    return _canonical(spec)


def _third_party_imports():
    """Top-level modules the package imports that are neither the standard library nor its own."""
    names = set()
    for path in (REPO / PKG).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - NEWER_STDLIB - {PKG}


def test_install_requires_names_every_third_party_import():
    requires = {_requirement_name(r) for r in _setup_lists()[0]}
    provides = importlib.metadata.packages_distributions()
    imported, missing = set(), []
    for module in sorted(_third_party_imports()):
        dists = {_canonical(d) for d in provides.get(module, ())}
        assert dists, f'{module}: imported by the package, provided by no installed distribution'
        if any(
            d.startswith('ros-') for d in dists
        ):  # the ROS wheels: package.xml, not install_requires
            continue
        imported |= dists
        if not dists & requires:
            missing.append(f'{module} ({", ".join(sorted(dists))})')
    assert not missing, f'imported, not in setup.py INSTALL_REQUIRES: {missing}'
    unused = requires - imported - USED_THROUGH_ANOTHER
    assert not unused, f'in INSTALL_REQUIRES, imported nowhere in the package: {sorted(unused)}'


def _pins(tmp_path):
    """requirements.txt split: the ROS wheels and setuptools (installed first), and every pin as a
    constraint (pip refuses extras in constraints)."""
    lines = [
        line.split('#')[0].strip() for line in (REPO / 'requirements.txt').read_text().splitlines()
    ]
    lines = [line for line in lines if line]
    first = [
        line for line in lines if line.startswith('ros-jazzy-') or line.startswith('setuptools==')
    ]
    constraints = tmp_path / 'constraints.txt'
    constraints.write_text(
        ''.join(
            line.split('[')[0] + line[line.find(']') + 1 :] + '\n' if '[' in line else line + '\n'
            for line in lines
        )
    )
    return first, constraints


def _wheelhouse_path():
    key = hashlib.sha256(
        (REPO / 'requirements.txt').read_bytes() + repr(_setup_lists()[0]).encode()
    )
    return WHEELHOUSE / key.hexdigest()[:16]


def _wheelhouse(first, constraints, source):
    """The wheels of ``first`` and of the package's requirements under the pins, built or fetched
    once
    for this requirements.txt and INSTALL_REQUIRES."""
    house = _wheelhouse_path()
    if (house / '.complete').is_file():
        return house
    if WHEELHOUSE.is_dir():
        shutil.rmtree(WHEELHOUSE)  # another requirements.txt's
    # pip wheel, not download: an sdist among the dependencies (EmPy) must be a wheel to install
    # offline
    proc = _run(
        [
            sys.executable,
            '-m',
            'pip',
            'wheel',
            '-q',
            '--no-build-isolation',
            '-w',
            house,
            '-c',
            constraints,
            *first,
            source,
        ],
        timeout=1800,
    )
    assert proc.returncode == 0, (
        f'filling the wheelhouse {house} failed (it needs the registry: '
        f'run `make wheelhouse` outside a network namespace):\n{proc.stdout}'
    )
    for own in house.glob(f'{PKG}-*.whl'):
        own.unlink()  # the package itself is installed from its sources
    (house / '.complete').touch()
    return house


def _pip(venv, *args, cwd=None):
    proc = _run(
        [
            venv / 'bin' / 'python',
            '-m',
            'pip',
            'install',
            '-q',
            '--no-compile',
            '--no-index',
            *args,
        ],
        timeout=1200,
        cwd=cwd,
    )
    assert proc.returncode == 0, f'pip install {" ".join(map(str, args))} failed:\n{proc.stdout}'


def _distributions(venv):
    proc = _run([venv / 'bin' / 'python', '-m', 'pip', 'list', '--format=freeze'], timeout=120)
    return {line.split('==')[0].lower() for line in proc.stdout.splitlines() if '==' in line}


@pytest.fixture(scope='module')
def clean_venv(tmp_path_factory):
    """A new venv with the ROS wheels, then ``pip install .``: the package and what it requires."""
    tmp = tmp_path_factory.mktemp('clean_venv')
    source = tmp / 'src'
    _copy_sources(source)
    first, constraints = _pins(tmp)
    house = _wheelhouse(first, constraints, source)
    venv = tmp / 'venv'
    proc = _run([sys.executable, '-m', 'venv', venv], timeout=300)
    assert proc.returncode == 0, proc.stdout
    _pip(venv, '--find-links', house, *first)
    ros = {d for d in _distributions(venv) if d.startswith('ros-')}
    # --no-index: beside the ROS wheels, the package needs nothing the wheelhouse's pins do not
    # hold
    _pip(venv, '--find-links', house, '--no-build-isolation', '-c', constraints, '.', cwd=source)
    added_ros = {d for d in _distributions(venv) if d.startswith('ros-')} - ros
    assert not added_ros, f'pip install . installed ROS distributions: {sorted(added_ros)}'
    return venv


def test_clean_venv_imports_every_module(clean_venv):
    """install_requires + the ROS wheels are all the package needs: every module imports."""
    code = (
        'import importlib, pkgutil, catheter_control\n'
        'for m in pkgutil.walk_packages(catheter_control.__path__, "catheter_control."):\n'
        '    importlib.import_module(m.name)\n'
        'print("imported", catheter_control.__file__)\n'
    )
    env = _env()
    env.pop('PYTHONPATH', None)
    proc = _run([clean_venv / 'bin' / 'python', '-c', code], timeout=300, env=env, cwd=clean_venv)
    assert proc.returncode == 0, proc.stdout
    assert str(clean_venv) in proc.stdout.splitlines()[-1]  # the installed copy, not the sources


@pytest.mark.parametrize('script', _setup_lists()[1])
def test_clean_venv_console_script_help(clean_venv, script):
    """Every console script answers --help with status 0 and its own name, without starting ROS."""
    env = _env()
    env.pop('PYTHONPATH', None)
    proc = _run([clean_venv / 'bin' / script, '--help'], timeout=120, env=env, cwd=clean_venv)
    assert proc.returncode == 0, proc.stdout
    assert script in proc.stdout, proc.stdout
    assert 'usage' in proc.stdout.lower(), proc.stdout


if __name__ == '__main__':  # make wheelhouse
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        _copy_sources(Path(tmp) / 'src')
        print(_wheelhouse(*_pins(Path(tmp)), Path(tmp) / 'src'))
