"""Sweep specs: expansion, ranges, hashing, clear errors."""
import pytest

from experiments.grid import SpecError, spec_from_table, tasks


def test_grid_times_seeds_with_fixed_overrides_and_one_hash_per_config():
    spec = spec_from_table({"scenario": "paper", "seeds": [1, 2], "set": {"run.duration_s": 5},
                            "grid": {"vdt.enabled": [True, False], "vdt.gamma": {"start": 2, "stop": 6, "step": 2}}})
    runs = tasks(spec)
    assert len(runs) == 2 * 3 * 2
    assert {(t.params["vdt.enabled"], t.params["vdt.gamma"], t.seed) for t in runs} == {
        (e, g, s) for e in (True, False) for g in (2, 4, 6) for s in (1, 2)}
    assert all(t.params["run.duration_s"] == 5 for t in runs)
    assert len({t.run_id for t in runs}) == len(runs)
    assert [t.run_id for t in tasks(spec)] == [t.run_id for t in runs]  # stable across expansions
    assert all('kind = "inproc"' in t.config and "duration_s = 5" in t.config for t in runs)


def test_ranges_with_num_and_float_steps():
    spec = spec_from_table({"grid": {"network.impairment.delay_s": {"start": 0.0, "stop": 0.3, "step": 0.1},
                                     "vdt.gamma": {"start": 1.0, "stop": 2.0, "num": 3}}})
    assert spec.grid["network.impairment.delay_s"] == [0.0, 0.1, 0.2, 0.3]
    assert spec.grid["vdt.gamma"] == [1.0, 1.5, 2.0]
    assert spec_from_table({"seeds": {"start": 3, "stop": 5}}).seeds == (3, 4, 5)


@pytest.mark.parametrize("table, message", [
    ({"grid": {"vdt.gamma": []}}, "grid.vdt.gamma = []"),
    ({"grid": {"vdt.gamma": {"start": 1}}}, "grid.vdt.gamma"),
    ({"grid": {"vdt.gamma": 3}}, "expected a list or a range"),
    ({"seeds": [1, 1]}, "distinct"),
    ({"colour": 1}, "colour: unknown key"),
    ({"set": {"vdt.gamma": 2}, "grid": {"vdt.gamma": [1]}}, "also in [set]"),
    ({"grid": {"run.seed": [1, 2]}}, "seeds = [...]"),
])
def test_bad_specs_name_the_key(table, message):
    with pytest.raises(SpecError, match=message.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        spec_from_table(table)


def test_an_invalid_grid_point_is_named_before_anything_runs():
    spec = spec_from_table({"grid": {"automaton.lam": [2.0, 0.5]}})
    with pytest.raises(SpecError, match=r"grid point automaton\.lam = 0\.5: .*lam"):
        tasks(spec)


def test_bare_dotted_keys_are_the_same_as_quoted_ones():
    import tomllib

    bare = tomllib.loads('[set]\nrun.duration_s = 60\nnetwork.propagation.model = "friis"\n'
                         '[grid]\nvdt.gamma = {start = 1.0, stop = 2.0, num = 2}\nvdt.enabled = [true]\n')
    quoted = tomllib.loads('[set]\n"run.duration_s" = 60\n"network.propagation.model" = "friis"\n'
                           '[grid]\n"vdt.gamma" = {start = 1.0, stop = 2.0, num = 2}\n"vdt.enabled" = [true]\n')
    a, b = spec_from_table(bare), spec_from_table(quoted)
    assert a == b and a.fixed == {"run.duration_s": 60, "network.propagation.model": "friis"}
    assert [t.run_id for t in tasks(a)] == [t.run_id for t in tasks(b)]
    assert "policy = \"distance\"" in tasks(a)[0].config  # the rest of [network] is kept


def test_num_ranges_are_rounded_and_integral_ranges_stay_integers():
    assert spec_from_table({"grid": {"x.y": {"start": 0, "stop": 0.3, "num": 4}}}).grid["x.y"] == [0.0, 0.1, 0.2, 0.3]
    assert spec_from_table({"grid": {"platoon.n": {"start": 5, "stop": 15, "num": 3}}}).grid["platoon.n"] == [5, 10, 15]


def test_a_bad_seed_range_is_named_seeds():
    with pytest.raises(SpecError, match=r"^seeds"):
        spec_from_table({"seeds": {"start": 3}})
