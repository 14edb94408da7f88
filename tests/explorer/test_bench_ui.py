from explorer.bench_ui import SCENARIOS, script, summary
from explorer.testing import intent


def test_every_scenario_is_measured_at_its_own_last_step():
    steps, marks = script()
    assert [m[0] for m in marks] == [name for name, _ in SCENARIOS]
    assert len(steps) == sum(len(part) for _, part in SCENARIOS) and marks[-1][1] == len(steps) - 1
    for (_, i), (_, part) in zip(marks, SCENARIOS):
        assert steps[i] is part[-1] and ("drag" in steps[i] or "seconds" in steps[i])


def test_summary_keeps_the_statistics_and_the_errors():
    steps, marks = script()
    report = {"steps": [{"step": s, "fps": 50.0, "p99_ms": 21.0, "junk": 1} for s in steps], "errors": ["x"]}
    out = summary(report, marks)
    assert out["errors"] == ["x"] and all(out[name] == {"fps": 50.0, "p99_ms": 21.0} for name, _ in marks)
    assert summary({"steps": [], "errors": []}, marks)[marks[0][0]] is None  # a run that stopped early


def test_the_scenarios_call_existing_intents():
    from explorer.controller import Controller

    ctl = Controller()
    for _, part in SCENARIOS:
        for step in part:
            if "ctl" in step:
                assert callable(intent(ctl, step["ctl"]))
