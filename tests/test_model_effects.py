"""One model through every test: effects of one kind compose, every observable counts every effect,
each virtual test honours an extra effect in its expected direction, caches know the model, and the
command line takes a user's plugin file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.analysis.stress import grain_stress
from riceomm.cli import main
from riceomm.effects import Model, PluginError, load_plugin
from riceomm.engine import EngineSettings, make_simulation
from riceomm.model.grain import GrainSpec, build_grain
from riceomm.protocols.sweep import Protocol, ProtocolError
from riceomm.virtual.adhesion import adhesion_test
from riceomm.virtual.registry import run_virtual_point, run_virtual_protocol
from riceomm.virtual.single_grain import apparent_modulus, single_grain_compression

from conftest import requires_plugin
from test_effects_contract import PLUGIN, two_grains

CPU = EngineSettings(platform="CPU")
QUIET = dict(log=lambda *a: None)
WCA = 2 ** (1 / 6) * (1 + 1e-12)


def _energy(asm, model, engine):
    sim = make_simulation(asm, model.effects(), engine, seed=1)
    return sim.context.getState(getEnergy=True).getPotentialEnergy()._value


@pytest.mark.parametrize("bonded", ["native", pytest.param("plugin", marks=requires_plugin)])
def test_two_angle_terms_compose(bonded):
    asm = two_grains()
    eng = EngineSettings(platform="Reference", bonded=bonded, lj="custom", integrator="native")
    extra = Model(K=100.0, effects=[{"type": "GrainHardness", "K": 50.0}])
    assert _energy(asm, extra, eng) == pytest.approx(_energy(asm, Model(K=150.0), eng), rel=1e-12)


@pytest.mark.parametrize("lj", ["custom", pytest.param("plugin", marks=requires_plugin)])
def test_two_pair_terms_compose_in_energy_and_stress(lj):
    """A second LJ in its own force group (10) adds exactly as a deeper well: LJ is linear in epsilon."""
    asm = two_grains()
    eng = EngineSettings(platform="Reference", lj=lj, bonded="native", integrator="native")
    two = Model(epsilon=1.0, effects=[{"type": "LJAdhesion", "epsilon": 0.5}])
    one = Model(epsilon=1.5)
    assert [e.group for e in two.effects()][-1] == 10
    assert _energy(asm, two, eng) == pytest.approx(_energy(asm, one, eng), rel=1e-12)
    w = [grain_stress(asm.positions, asm.box, asm.n_beads, m.effects(), asm.excluded_pairs()).virial for m in (two, one)]
    np.testing.assert_allclose(w[0], w[1], rtol=1e-12, atol=1e-12)


def test_an_extra_effect_moves_the_grain_modulus():
    """The stiffening MoistureHardness raises the modulus of a dry grain (1.2) and lowers a wet one's (1.6)."""
    strains = np.linspace(0, 0.1, 6)
    ref = EngineSettings(platform="Reference")
    for wr, sign in ((1.2, 1), (1.6, -1)):
        g = build_grain(GrainSpec(n_beads=40, water_ratio=wr))
        base = apparent_modulus(single_grain_compression(g, Model(), strains, engine=ref))
        moist = apparent_modulus(single_grain_compression(g, Model(effects=[{"type": "MoistureHardness"}]), strains,
                                                          engine=ref))
        assert sign * (moist - base) > 0.05 * base


def test_an_extra_pair_term_in_another_group_counts_in_the_pull_off_force(tmp_path):
    """With the LJ purely repulsive the pull-off force is ~0; a user's glue (force group 10) makes it stick."""
    load_plugin(PLUGIN)
    small = dict(n_beads=40, preload=100.0, approach_speed=0.5, hold_time=1.0, pull_speed=0.4, max_pull_distance=4.0)
    glue = Model(cutoff=WCA, effects=[{"type": "StarchGlue", "eps_g": 2.0}])
    got = {}
    for name, model in (("glue", glue), ("bare", Model(cutoff=WCA))):  # the same seed: the same placement
        rows = {r["observable"]: r["value"] for r in adhesion_test(small, tmp_path / name, CPU, model=model, **QUIET)}
        got[name] = rows["pull_off_force"]
    # (measured on the pull-off test's version 3, seed 1's placement: glue 4.7, bare 0.0; version 2's centred
    # layout gave the glue > 5, the bound before)
    assert got["bare"] < 1.0 and got["glue"] > 3.0 and got["glue"] > 5 * got["bare"]


def test_an_extra_hardness_term_leaves_a_looser_moulded_ball(tmp_path):
    """A second angle term (K 100 + 900) in the moulding test: hard grains reach the moulding stress at a
    smaller strain and stay looser. One 8-grain packing decides little, and which packing a seed gives
    depends on the CPU kind (other SIMD rounding, then chaos): moulded to stress 8, on AMD Zen 4 seeds 1
    and 2 gave strain 0.56, 0.54 vs 0.47, 0.43 and void fraction 0.21, 0.18 vs 0.31, 0.31; on Zen 3
    seeds 1-6 gave strain 0.50 0.52 0.48 0.49 0.45 0.53 vs 0.50 0.44 0.39 0.46 0.35 0.44 (paired t -4.1)
    and void 0.32 0.23 0.27 0.30 0.31 0.24 vs 0.29 0.32 0.36 0.33 0.39 0.35 (one seed the other way).
    So six packings, each moulded with and without the term (the same packing), and the paired
    differences: the strain's beyond twice its standard error, the void fraction's mean above zero
    (the moulded state: after the release the 8-grain ball's void fraction moves by +-0.03 from run
    to run)."""
    toml = tmp_path / "mould.toml"
    text = """kind = "molding"
system = "quick8"
[run]
n_beads = 40
fill_mass_g = 24.0
speed_mm_s = 2.0
tau_s = 2.0
molding_stress = 8.0
hold_time = 0.5
release_time = 2.0
final_relax_time = 0.3
seeds = [1, 2, 3, 4, 5, 6]
"""
    toml.write_text(text)
    (tmp_path / "hard.toml").write_text(text + '[[effects]]\ntype = "GrainHardness"\nK = 900.0\n')
    one_thread = EngineSettings(platform="CPU", threads=1)  # reproducible (issue 12: threads reorder sums)
    base, hard = (run_virtual_protocol(Protocol(str(tmp_path / f)), tmp_path / "runs" / f, one_thread, **QUIET)
                  for f in ("mould.toml", "hard.toml"))
    got = [d.pivot_table(index="seed", columns="observable", values="value") for d in (base, hard)]
    assert list(got[0].index) == list(got[1].index) == [1, 2, 3, 4, 5, 6]
    assert (got[0]["stress_reached"] == 1).all() and (got[1]["stress_reached"] == 1).all()
    sooner = got[1]["molding_strain"] - got[0]["molding_strain"]
    assert sooner.mean() < -2 * sooner.std(ddof=1) / np.sqrt(len(sooner)), sooner
    looser = got[1]["void_fraction_molded"] - got[0]["void_fraction_molded"]
    assert looser.mean() > 0, looser
    assert base["model_key"].iloc[0] != hard["model_key"].iloc[0]


def test_a_virtual_point_of_another_model_is_not_reused(tmp_path):
    params = dict(n_beads=40, max_strain=0.1, strain_step=0.05)
    ref = EngineSettings(platform="Reference")
    run_virtual_point("single_grain", params, tmp_path, ref, model=Model(), **QUIET)
    with pytest.raises(ValueError, match="another model"):
        run_virtual_point("single_grain", params, tmp_path, ref, model=Model(effects=[{"type": "MoistureHardness"}]),
                          **QUIET)


def test_effects_command_lists_the_library_and_a_plugin(capsys):
    assert main(["effects", "--plugin", str(PLUGIN), "--format", "json"]) == 0
    rows = {d["name"]: d for d in json.loads(capsys.readouterr().out)}
    library = {"GrainHardness", "GrainCore", "LJAdhesion", "MoistureHardness", "SoftSurfaceLayer",
               "LoadHistoryAdhesion", "CapillaryBridge", "ContactDamping", "PlasticCreep"}
    assert library <= set(rows) and len(rows) >= 10
    assert rows["StarchGlue"]["source"].startswith("file ")
    assert rows["LJAdhesion"]["parameters"]["epsilon"]["unit"] == "epsilon"
    assert all(rows[n]["moves"] for n in library)
    assert not any(n.startswith("_") for n in rows)
    assert main(["effects", "--plugin", "nosuch.py"]) == 2


def test_a_duplicate_effect_name_names_both_sources(tmp_path):
    f = tmp_path / "dup.py"
    f.write_text("from riceomm.effects import Effect\nclass LJAdhesion(Effect):\n    pass\n")
    with pytest.raises(PluginError, match=r"LJAdhesion.*built-in.*dup\.py"):
        load_plugin(f)


def test_protocol_file_effects_and_plugins(tmp_path):
    (tmp_path / "glue.py").write_text(PLUGIN.read_text())  # a copy under another path: the same name twice
    bad = tmp_path / "bad.toml"
    bad.write_text('system = "quick8"\nplugins = ["glue.py"]\n[run]\nK = 100.0\n')
    with pytest.raises(PluginError, match="StarchGlue.*defined twice"):
        load_plugin(PLUGIN)
        Protocol(str(bad))
    for text, match in (('[[effects]]\ntype = "Nosuch"\n', "Nosuch"),
                        ('[[effects]]\ntype = "SoftSurfaceLayer"\nthickness = -1\n', "thickness=-1"),
                        ('[sweep2]\nK = [1.0]\n', "sweep2"),
                        ('effects = 3\n', "array of tables")):
        p = tmp_path / "p.toml"
        p.write_text('system = "quick8"\n' + text)
        with pytest.raises((ProtocolError, ValueError), match=match) as info:
            Protocol(str(p))
        assert str(p) in str(info.value)


def test_protocol_and_compare_run_a_users_plugin(tmp_path, capsys):
    """The README's end-to-end example: a user's file on the command line, in protocol and compare."""
    effects = tmp_path / "glue.json"
    effects.write_text(json.dumps([{"type": "StarchGlue", "eps_g": 0.5}]))
    assert main(["protocol", "sim2", "--scale", "quick", "--only", "epsilon=1.0", "--steps", "500",
                 "--plugin", str(PLUGIN), "--effects", str(effects), "--out", str(tmp_path / "runs"),
                 "--no-progress"]) == 0
    run = json.loads((tmp_path / "runs" / "sim2-quick" / "epsilon1" / "run.json").read_text())
    assert [d["type"] for d in run["config"]["model"]["effects"]] == ["StarchGlue"]
    frames = pd.read_csv(tmp_path / "runs" / "sim2-quick" / "epsilon1" / "frames.csv")
    assert frames["model_key"].nunique() == 1
    assert main(["compare", "--targets", "modulus", "--plugin", str(PLUGIN), "--effects", str(effects),
                 "--out", str(tmp_path / "cmp")]) == 0
    summary = json.loads((tmp_path / "cmp" / "summary.json").read_text())
    assert summary["effects_simulated"]["modulus"][-1] == "StarchGlue"
    assert summary["model"]["effects"][0]["type"] == "StarchGlue"
    assert "StarchGlue" in (tmp_path / "cmp" / "report.md").read_text()
    assert main(["compare", "--targets", "nosuch"]) == 2
    assert main(["compare", "--targets", "modulus", "--effects", str(tmp_path / "none.json")]) == 2


def test_adding_the_missing_effect_lowers_the_modulus_error(tmp_path):
    """The paper's grain moduli fall with the water ratio; the base model's do not. Adding the
    moisture-dependent hardness (an effect of the library) lowers the modulus chi^2."""
    chi2 = []
    for name, extra in (("base", []), ("moist", [{"type": "MoistureHardness"}])):
        f = tmp_path / f"{name}.json"
        f.write_text(json.dumps(extra))
        assert main(["compare", "--targets", "modulus", "--effects", str(f), "--out", str(tmp_path / name)]) == 0
        chi2.append(json.loads((tmp_path / name / "summary.json").read_text())["chi2_per_dof"])
    assert chi2[1] < 0.5 * chi2[0]


def test_an_installed_package_adds_effects_through_its_entry_points(tmp_path, monkeypatch):
    from riceomm.effects import available, registry

    dist = tmp_path / "ricefake-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: ricefake\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[riceomm.effects]\nfake = ricefake_effects\n")
    (tmp_path / "ricefake_effects.py").write_text(
        "from riceomm.effects import Effect\n\n\nclass FakePackageEffect(Effect):\n    physics = 'a test'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)
    got = available()
    assert "FakePackageEffect" in got
    assert got["FakePackageEffect"].describe()["source"] == "package ricefake (entry point fake)"


def test_protocol_files_sweep_effect_parameters(tmp_path):
    """``"Type.param"`` keys set or sweep a parameter of an [[effects]] entry, in compression and virtual
    protocols; the swept column carries the parameter's unit."""
    comp = tmp_path / "c.toml"
    comp.write_text('system = "quick8"\n[[effects]]\ntype = "SoftSurfaceLayer"\n[run]\n"SoftSurfaceLayer.thickness" = 0.1\n'
                    'K = 100.0\nepsilon = 1.0\ncutoff = 2.5\n[sweep]\n"SoftSurfaceLayer.A" = [1.0, 3.0]\n')
    cfgs = Protocol(str(comp)).configs(EngineSettings(platform="Reference"))
    assert [(c.model.extra[0]["A"], c.model.extra[0]["thickness"]) for c in cfgs] == [(1.0, 0.1), (3.0, 0.1)]
    assert cfgs[0].model.key() != cfgs[1].model.key()
    for text, match in (('[sweep]\n"Nosuch.A" = [1.0]\n', "'Nosuch' which is not in|Nosuch"),
                        ('[[effects]]\ntype = "SoftSurfaceLayer"\n[sweep]\n"SoftSurfaceLayer.B" = [1.0]\n', "'B'"),
                        ('[[effects]]\ntype = "SoftSurfaceLayer"\n[sweep]\n"SoftSurfaceLayer.A" = [-1.0]\n', "A=-1")):
        comp.write_text('system = "quick8"\n' + text.replace("[sweep]", "[run]\nK = 100.0\nepsilon = 1.0\ncutoff = 2.5\n[sweep]"))
        with pytest.raises((ProtocolError, ValueError), match=match):
            Protocol(str(comp))
    virt = tmp_path / "v.toml"
    virt.write_text('kind = "single_grain"\n[[effects]]\ntype = "MoistureHardness"\n[run]\nn_beads = 40\n'
                    'water_ratio = 1.2\nmax_strain = 0.1\nstrain_step = 0.05\n[sweep]\n"MoistureHardness.strength" = [0.0, 1.0]\n')
    df = run_virtual_protocol(Protocol(str(virt)), tmp_path / "runs", EngineSettings(platform="Reference"), **QUIET)
    mod = df[df["observable"] == "grain_apparent_modulus"].set_index("MoistureHardness.strength")["value"]
    assert mod[1.0] > mod[0.0]
