"""Registries and plug-ins: a user's focus measure and cue estimator go through the built-ins' path.

References: the IQM registered under another name must give the built-in IQM's numbers exactly (same
path); a measure whose gain exponent is known in closed form (variance: 2; its square root: 1) must be
measured so; a broken plug-in must stop with one line naming it and leave files already written
byte-identical (hashes before and after).
"""

import hashlib
import math
import os
import subprocess
import venv
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import vtcsuite as vs
from vtcsuite.analysis import focus as F
from vtcsuite.analysis.derivatives import DERIVATIVE_METHODS
from vtcsuite.cli import main
from vtcsuite.errors import PluginError
from vtcsuite.registry import Registry, load_reference

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "vtcsuite-dog-measure"
EXAMPLE_FILE = EXAMPLE / "src" / "dog_measure" / "__init__.py"
SPEC = {"camera.resolution_px": [96, 72], "camera.focus_distance_mm": 250.0, "camera.aperture_radius_mm": 14.0,
        "trajectory.start_mm": 1000.0, "trajectory.stop_mm": 400.0, "trajectory.step_mm": 50.0,
        "target.textures": ["grass", "noise_b050"], "render.renderer": "reference", "iqm.Lc": 3, "iqm.Lr": 2}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("plugins") / "ds"
    vs.render_dataset(vs.load_spec("paper", overrides=SPEC), out)
    return out


@pytest.fixture
def clean_registry():
    """Run-time registrations made by a test are removed after it."""
    before_m, before_e = set(F.FOCUS_MEASURES.names()), set(DERIVATIVE_METHODS.names())
    yield
    for reg, before in ((F.FOCUS_MEASURES, before_m), (DERIVATIVE_METHODS, before_e)):
        for name in set(reg.names()) - before:
            reg.unregister(name)
        reg.forget()


def _var(image, *, window=None):
    return float(np.var(np.asarray(image, float)))


def _sqrt_var(image, *, window=None):
    return math.sqrt(_var(image))


# -- the registry itself ------------------------------------------------------------------------
def test_unknown_name_lists_the_known_ones():
    with pytest.raises(PluginError, match=r"unknown focus measure 'dogg'; choose one of iqm, tenengrad"):
        F.FOCUS_MEASURES.resolve("dogg")


def test_gain_exponent_measured_or_declared(clean_registry):
    vs.register_measure("v", _var)
    vs.register_measure("sv", _sqrt_var)
    vs.register_measure("declared", _var, gain_exponent=3)
    assert F.GAIN_EXPONENTS["v"] == 2 and F.FOCUS_MEASURES.resolve("v").meta["gain_exponent_source"] == "measured"
    assert F.GAIN_EXPONENTS["sv"] == 1
    assert F.GAIN_EXPONENTS["declared"] == 3
    assert F.GAIN_EXPONENTS["tenengrad"] == 2 and F.GAIN_EXPONENTS["iqm"] == 1  # the built-ins' declarations


def test_a_name_is_not_taken_twice_nor_a_builtin_shadowed(clean_registry):
    with pytest.raises(PluginError, match="'iqm' is already registered .built-in."):
        vs.register_measure("iqm", _var)
    vs.register_measure("mine", _var)
    with pytest.raises(PluginError, match="already registered"):
        vs.register_measure("mine", _sqrt_var)
    vs.register_measure("mine", _sqrt_var, replace=True)
    assert F.GAIN_EXPONENTS["mine"] == 1
    with pytest.raises(PluginError, match="no ':'"):
        vs.register_measure("a:b", _var)


def test_references_to_a_module_and_to_a_file():
    fn, origin = load_reference("numpy:var", what="focus measure")
    assert fn is np.var and origin == "module numpy"
    p = F.FOCUS_MEASURES.resolve(f"{EXAMPLE_FILE}:dog_energy")
    assert p.meta["gain_exponent"] == 2 and p.meta["gain_exponent_source"] == "declared"
    assert p.origin.startswith("file ") and "sha256" in p.origin


@pytest.mark.parametrize("source, match", [
    ("import not_a_module_anywhere\ndef m(image, *, window=None):\n    return 1.0\n",
     r"importing .*failed: ModuleNotFoundError"),
    ("def m(image):\n    return 1.0\n", r"wrong signature"),
    ("def m(image, *, window=None):\n    return float('nan')\n", r"returned nan on the 48 x 48 check image"),
    ("def m(image, *, window=None):\n    raise RuntimeError('boom')\n", r"raised RuntimeError .*boom"),
    ("def m(image, *, window=None):\n    return 'sharp'\n", r"returned str 'sharp', not a number"),
    ("m = 3\n", r"int object is not callable"),
])
def test_bad_plugins_are_one_line_errors_naming_them(tmp_path, source, match):
    f = tmp_path / "bad_measure.py"
    f.write_text(source)
    with pytest.raises(PluginError, match=match) as exc:
        F.FOCUS_MEASURES.resolve(f"{f}:m")
    assert "\n" not in str(exc.value) and "bad_measure.py" in str(exc.value)


def test_entry_points_load_on_demand_and_a_broken_one_stops_nothing_else(monkeypatch):
    eps = [metadata.EntryPoint("dog", "dog_measure:dog_energy", "vtcsuite.measures"),
           metadata.EntryPoint("broken", "no_such_plugin_module:fn", "vtcsuite.measures")]
    monkeypatch.syspath_prepend(str(EXAMPLE / "src"))
    reg = Registry("focus measure", "vtcsuite.measures", check=F._check_measure)
    reg.register("iqm", F.iqm, builtin=True, gain_exponent=1)
    monkeypatch.setattr("vtcsuite.registry.metadata.entry_points", lambda group: [e for e in eps if e.group == group])
    assert reg.names() == ["iqm", "broken", "dog"]
    assert reg.resolve("dog").meta["gain_exponent"] == 2
    assert "entry point vtcsuite.measures:dog" in reg.resolve("dog").origin
    with pytest.raises(PluginError, match=r"focus measure 'broken' \(entry point vtcsuite.measures:broken.*ModuleNotFound"):
        reg.resolve("broken")
    assert "broken" in reg.broken() and reg.resolve("iqm").builtin


# -- one path for every measure -------------------------------------------------------------------
def test_a_registered_copy_of_the_iqm_gives_the_iqm_exactly(dataset, clean_registry):
    vs.register_measure("iqm_copy", lambda image, *, window=None: F.iqm(image, window=window, Lc=3, Lr=2),
                        gain_exponent=1)
    a = vs.analyze(dataset, measures=["iqm_copy"], write=False)
    for t in a.textures.values():
        np.testing.assert_array_equal(t.measures["iqm_copy"].series, t.iqm)
        assert t.measures["iqm_copy"].metrics == t.measures["iqm"].metrics
        assert t.measures["iqm"].metrics.vtc_ratio_median == t.metrics.vtc_ratio_median
    assert set(a.ranking) == {"iqm", "iqm_copy"}


def test_estimator_plugin_through_the_same_metrics(dataset, clean_registry):
    from vtcsuite.analysis.derivatives import local_polynomial

    vs.register_estimator("lp_copy", lambda t, y: local_polynomial(t, y))
    a = vs.analyze(dataset, method="lp_copy", alt_method=None, write=False)
    b = vs.analyze(dataset, method="local_poly", alt_method=None, write=False)
    for name in a.textures:
        assert a.textures[name].metrics == b.textures[name].metrics
    assert a.document["config"]["estimators"]["lp_copy"]["origin"] == "registered"


def test_cli_ranks_a_measure_from_the_users_file(dataset, capsys):
    rc = main(["analyze", str(dataset), "--measure", f"{EXAMPLE_FILE}:dog_energy,tenengrad"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "measure" in out and "gain n" in out and "dog_energy" in out and "tenengrad" in out and "best:" in out
    doc = vs.analyze(dataset, measures=[f"{EXAMPLE_FILE}:dog_energy"], write=False).document
    assert f"{EXAMPLE_FILE}:dog_energy" in doc["measures"]["measures"]


def test_a_plugin_that_fails_on_a_frame_damages_nothing(dataset, tmp_path, capsys):
    assert main(["analyze", str(dataset)]) == 0
    before = {p: _sha(p) for p in sorted(dataset.rglob("*")) if p.is_file()}
    f = tmp_path / "flaky.py"
    f.write_text("import numpy as np\n"
                 "def m(image, *, window=None):\n"
                 "    y = np.asarray(image, float)\n"
                 "    if y.shape[0] > 60:  # passes the 48 x 48 check, fails on the frames\n"
                 "        return float('nan')\n"
                 "    return float(y.var())\n")
    capsys.readouterr()
    rc = main(["analyze", str(dataset), "--measure", f"{f}:m"])
    err = capsys.readouterr().err
    assert rc == 2
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1 and "flaky.py:m" in errors[0] and "returned nan on grass frame" in errors[0]
    after = {p: _sha(p) for p in sorted(dataset.rglob("*")) if p.is_file() and ".vtcsuite.lock" not in p.name}
    assert {p: h for p, h in before.items() if ".vtcsuite.lock" not in p.name} == after
    rc = main(["analyze", str(dataset), "--method", f"{f}:nope"])
    assert rc == 2 and "has no attribute 'nope'" in capsys.readouterr().err


def test_report_has_the_exponent_predictor_and_measure_sections(dataset, tmp_path):
    assert main(["analyze", str(dataset)]) == 0
    out = tmp_path / "rep"
    assert main(["report", str(dataset), "--out", str(out), "--measure", f"{EXAMPLE_FILE}:dog_energy"]) == 0
    md = (out / "summary.md").read_text()
    for title in ("Exponent of the IQM against the blur radius", "Band-limited spectral predictor of the IQM",
                  "Focus measures beside the IQM"):
        assert f"## {title}" in md, title
    assert "dog_energy" in md and (out / "figures" / "predictor.png").is_file()
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert set(m["exponent"]) == {"grass", "noise_b050"} and m["predictor"]["model"] == "reference"
    assert m["focus_measures"]["as_defined"]["ranking"]


# -- the example package, installed --------------------------------------------------------------
@pytest.mark.slow
def test_example_package_installed_into_a_throwaway_environment(dataset, tmp_path):
    """pip-installs examples/vtcsuite-dog-measure into a fresh virtual environment that sees this one's
    packages (no network: --no-deps --no-build-isolation), then runs it through the command line by its
    entry-point names."""
    import site
    import sysconfig

    env_dir = tmp_path / "env"
    venv.EnvBuilder(system_site_packages=False, with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    env_site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                              capture_output=True, text=True, check=True).stdout.strip()
    # the throwaway environment sees this one's packages (vtcsuite and its dependencies, however installed):
    # a .pth line that adds this environment's site folder with its own .pth files (an editable install's finder)
    ours = [p for p in {sysconfig.get_paths()["purelib"], *site.getsitepackages()} if Path(p).is_dir()]
    (Path(env_site) / "_vtcsuite_parent.pth").write_text(
        "".join(f"import site; site.addsitedir({p!r})\n" for p in ours))
    envvars = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    envvars.update(PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
    r = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-build-isolation", str(EXAMPLE)],
                       capture_output=True, text=True, env=envvars, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    r = subprocess.run([str(py), "-m", "vtcsuite", "analyze", str(dataset), "--measure", "dog", "--method",
                        "quadratic"], capture_output=True, text=True, env=envvars, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "dog" in r.stdout and "entry point vtcsuite.measures:dog" in r.stdout
