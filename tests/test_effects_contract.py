"""The contract every registered effect keeps (built-ins and a user's plugin file), on the Reference
platform: serialisation, exact neutrality at strength 0, forces = -grad U, reported stress =
-dU/d(affine strain of the grain centres), live strength = rebuilt System, named parameter errors."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import openmm
import pytest

from riceomm import units
from riceomm.analysis.stress import effects_virial
from riceomm.effects import Model, available, effect_from_dict, load_plugin
from riceomm.engine import EngineSettings, make_simulation
from riceomm.model.assembly import GrainAssembly
from riceomm.model.grain import GrainSpec, build_grain

from conftest import PLATFORMS

PLUGIN = Path(__file__).parent / "plugins" / "starch_glue.py"
load_plugin(PLUGIN)
load_plugin(Path(__file__).parent / "plugins" / "wet_stiffening.py")  # a second user file: an angle term
REF = EngineSettings(platform="Reference", lj="custom", bonded="native", integrator="native", temperature=0.0)
NAMES = [n for n in available() if n != "SoftRepulsion"] + ["SoftRepulsion"]


def two_grains(seed=0, water_ratio=1.2):
    """Two 30-bead grains pressed into contact along x (closest beads inside the LJ contact), a box
    that holds every effect's range; bead positions jittered so that every angle is deformed.
    The default water ratio is off the moisture reference."""
    g = build_grain(GrainSpec(n_beads=30, water_ratio=water_ratio))
    a = g.positions - g.positions.mean(axis=0)
    ext = np.ptp(a, axis=0)
    b = a + [ext[0] + 0.9, 0.3, 0.2]
    x = np.concatenate([a, b]) + np.random.default_rng(seed).normal(0, 0.04, (60, 3))
    box = np.array([2 * ext[0] + 7.0, ext[1] + 6.0, ext[2] + 6.0])
    return GrainAssembly(g, x - x.min(axis=0) + 2.5, box)


def prepared(name, asm, strength=1.0, seed=1):
    """A Simulation of base model + the effect; its updaters run once and its state is then set to
    random values (any state must keep the contract)."""
    model = Model(effects=[{"type": name, "strength": strength}])
    effects = model.effects()
    sim = make_simulation(asm, effects, REF, seed=1)
    eff = effects[-1]
    for u in sim.updaters:
        u.report(sim, None)
    if eff.state:
        rng = np.random.default_rng(seed)
        eff.load_state({k: v + rng.uniform(0.0, 0.1, v.shape) for k, v in eff.state.items()}, sim.context)
    return sim, eff, effects


def energy_forces(ctx, groups=None):
    kw = {} if groups is None else {"groups": groups}
    st = ctx.getState(getEnergy=True, getForces=True, **kw)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


@pytest.mark.parametrize("name", NAMES)
def test_round_trip_and_model_key(name):
    e = available()[name]()
    again = effect_from_dict(e.to_dict())
    assert type(again) is type(e) and again.to_dict() == e.to_dict()
    m = Model(K=50, effects=[e.to_dict()])
    m2 = Model.from_dict(m.to_dict())
    assert m2 == m and m2.key() == m.key() and m.key() != Model(K=50).key()


@pytest.mark.parametrize("name", NAMES)
def test_strength_zero_is_exactly_the_base_model(name):
    asm = two_grains()
    base = make_simulation(asm, Model().effects(), REF, seed=1)
    sim, _, _ = prepared(name, asm, strength=0.0)
    sim.context.setPositions(asm.positions)
    e0, f0 = energy_forces(base.context)
    e1, f1 = energy_forces(sim.context)
    assert e1 == pytest.approx(e0, rel=1e-13, abs=1e-12)
    np.testing.assert_allclose(f1, f0, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("name", NAMES)
def test_forces_are_minus_the_energy_gradient(name):
    asm = two_grains()
    sim, eff, _ = prepared(name, asm)
    ctx, g = sim.context, {eff.group}
    x = asm.positions.copy()
    ctx.setPositions(x)
    e, f = energy_forces(ctx, g)
    assert np.abs(f).max() > 1e-6 or name == "SoftRepulsion", f"{name} exerts no force in the test configuration"
    rng = np.random.default_rng(3)
    h = 1e-5
    for i in rng.choice(len(x), 8, replace=False):
        for a in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, a] += h
            xm[i, a] -= h
            ctx.setPositions(xp)
            ep = energy_forces(ctx, g)[0]
            ctx.setPositions(xm)
            em = energy_forces(ctx, g)[0]
            assert f[i, a] == pytest.approx(-(ep - em) / (2 * h), rel=1e-5, abs=1e-6)


def _affine_energy(ctx, asm, group, axis, lam):
    x = asm.positions.reshape(asm.n_grains, asm.n_beads, 3)
    c = x.mean(axis=1, keepdims=True)
    y = x.copy()
    y[..., axis] += c[..., axis] * (lam - 1)
    box = asm.box.copy()
    box[axis] *= lam
    ctx.setPeriodicBoxVectors(*(openmm.Vec3(*(np.eye(3)[k] * box[k])) for k in range(3)))
    ctx.setPositions(y.reshape(-1, 3))
    return energy_forces(ctx, {group})[0]


@pytest.mark.parametrize("name", NAMES)
def test_reported_stress_is_minus_the_affine_energy_derivative(name):
    asm = two_grains()
    sim, eff, _ = prepared(name, asm)
    ctx = sim.context
    ctx.setPositions(asm.positions)
    rng = np.random.default_rng(5)
    v = rng.normal(0, 0.3, asm.positions.shape)
    w = effects_virial([eff], asm.positions, asm.box, asm.n_beads, asm.excluded_pairs(), velocities=v, context=ctx)
    if eff.stress_role == "dissipative":
        # no energy: its virial is sum_I X_I (x) F_I of the grain forces (no pair crosses the box here)
        f = eff.strength * eff.bead_forces(asm.positions, v, asm.box, asm.n_beads)
        big_f = f.reshape(asm.n_grains, asm.n_beads, 3).sum(axis=1)
        np.testing.assert_allclose(w, asm.centres().T @ big_f, rtol=1e-9, atol=1e-9)
        assert np.abs(w).max() > 1e-3
        return
    # an independent Richardson-extrapolated central difference (steps 2e-5 and 1e-5: small enough that
    # pairs crossing a C1 cut-off inside the step do not matter)
    ref = np.zeros(3)
    for a in range(3):
        d = [(_affine_energy(ctx, asm, eff.group, a, 1 + h) - _affine_energy(ctx, asm, eff.group, a, 1 - h)) / (2 * h)
             for h in (2e-5, 1e-5)]
        ref[a] = -(4 * d[1] - d[0]) / 3
    scale = max(1.0, np.abs(ref).max())
    # pair formula: exact; general path (central difference, step AFFINE_STEP): to 1e-4
    rtol = 1e-7 if eff.stress_role == "pair" else 1e-4
    np.testing.assert_allclose(np.diag(w), ref, rtol=rtol, atol=rtol * scale)
    np.testing.assert_allclose(w - np.diag(np.diag(w)), 0, atol=1e-6 * scale) if eff.stress_role != "pair" else None
    if eff.stress_role == "intra":
        assert np.allclose(ref, 0, atol=1e-8)  # rigid grain translations do not change it: it is intra-grain
    else:
        assert np.abs(ref).max() > 1e-4, f"{name} carries no stress in the test configuration"


@pytest.mark.parametrize("name", NAMES)
def test_live_strength_equals_a_rebuilt_system(name):
    asm = two_grains()
    sim, eff, effects = prepared(name, asm)
    state = eff.state_dict()
    eff.set_strength(sim.context, 0.37)
    sim.context.setPositions(asm.positions)
    e_live, f_live = energy_forces(sim.context)
    rebuilt = Model(effects=[{"type": name, "strength": 0.37}]).effects()
    new = make_simulation(asm, rebuilt, REF, seed=1)
    if state:
        rebuilt[-1].load_state(state, new.context)
    e_new, f_new = energy_forces(new.context)
    assert e_live == pytest.approx(e_new, rel=1e-12, abs=1e-10)
    np.testing.assert_allclose(f_live, f_new, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_bad_and_unknown_parameters_are_named(name):
    cls = available()[name]
    with pytest.raises(ValueError, match="nosuch"):
        cls(nosuch=1.0)
    with pytest.raises(ValueError, match="strength"):
        cls(strength=-1)
    for pname, p in cls.parameters.items():
        with pytest.raises(ValueError, match=f"{pname}='abc'"):
            cls(**{pname: "abc"})
        bad = p.low - 1.0 if p.low is not None else (p.high + 1.0 if p.high is not None else None)
        if bad is not None:
            with pytest.raises(ValueError, match=f"{name}.{pname}"):
                cls(**{pname: bad})
    with pytest.raises(ValueError, match=r"effects\[0\].*nosuch"):
        Model(effects=[{"type": name, "nosuch": 1}])


def test_every_effect_describes_itself():
    for name, cls in available().items():
        d = cls.describe()
        assert d["physics"] and d["stress"] and d["source"]
        for p in d["parameters"].values():
            assert p["unit"] and p["bounds"] and p["doc"]
    assert available()["StarchGlue"].describe()["source"] == f"file {PLUGIN.resolve()}"
    assert available()["LJAdhesion"].describe()["source"] == "built-in"


@pytest.mark.parametrize("name", NAMES)
def test_cpu_platform_agrees_with_reference(name):
    """Each effect runs on the CPU platform too (single-precision custom forces: 1e-4 relative)."""
    if "CPU" not in PLATFORMS:
        pytest.skip("no CPU platform")
    asm = two_grains()
    sim, eff, _ = prepared(name, asm)
    state = eff.state_dict()
    ref = energy_forces(sim.context, {eff.group})
    effects = Model(effects=[{"type": name}]).effects()
    cpu = make_simulation(asm, effects, EngineSettings(platform="CPU", temperature=0.0), seed=1)
    if state:
        effects[-1].load_state(state, cpu.context)
    got = energy_forces(cpu.context, {effects[-1].group})
    scale = max(1.0, np.abs(ref[1]).max())
    assert got[0] == pytest.approx(ref[0], rel=1e-4, abs=1e-4)
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-4, atol=1e-4 * scale)


def test_a_bad_plausible_strength_or_plugin_kind_is_refused_at_class_definition():
    from riceomm.effects import Effect

    for bad in ((10.0, 0.0), (-1.0, 2.0), "0-10", (0.0,), (0.0, "x")):
        with pytest.raises(TypeError, match="plausible_strength"):
            type("BadRange", (Effect,), {"stress_role": "none", "plausible_strength": bad})
    with pytest.raises(TypeError, match="plugin_kind='nosuch'"):
        type("BadKind", (Effect,), {"stress_role": "none", "plugin_kind": "nosuch"})


#: (effect, water ratio) pairs where the effect says it adds nothing (Effect.vanishes_for).
VANISHING = [(n, w) for n in NAMES for w in (1.2, 1.4, 1.6) if available()[n]().vanishes_for(w)]


def test_the_vanishing_contract_has_cases():
    assert ("MoistureHardness", 1.4) in VANISHING and ("MoistureHardness", 1.2) not in VANISHING


@pytest.mark.parametrize("engine", [REF, EngineSettings()], ids=["reference-native", "default"])
@pytest.mark.parametrize("name,water_ratio", VANISHING)
def test_an_effect_that_vanishes_gives_the_base_models_run_bit_for_bit(name, water_ratio, engine):
    """Where an effect says it adds nothing, the comparison shares the base model's runs: 200 Langevin
    steps with it must be the base model's, to the last bit, on the same platform."""
    asm = two_grains(water_ratio=water_ratio)
    engine = replace(engine, temperature=units.PAPER_REDUCED_TEMPERATURE)
    runs = []
    for model in (Model(), Model(effects=[{"type": name}])):
        sim = make_simulation(asm, model.effects(), engine, seed=3)
        assert not sim.updaters
        sim.step(200)
        st = sim.context.getState(getPositions=True, getVelocities=True, getEnergy=True)
        runs.append((sim.context.getPlatform().getName(), st.getPotentialEnergy()._value,
                     st.getPositions(asNumpy=True)._value, st.getVelocities(asNumpy=True)._value))
    (p0, e0, x0, v0), (p1, e1, x1, v1) = runs
    assert p1 == p0 and e1 == e0
    np.testing.assert_array_equal(x1, x0)
    np.testing.assert_array_equal(v1, v0)
    assert not np.array_equal(x0, asm.positions)  # it moved
