"""Intent objects: the controller composes camera / files / imports / edits objects (no mixins),
every object declares its fields in __init__, and test scripts reach intents by dotted name."""
from __future__ import annotations

import pytest

from explorer.camera_intents import CameraIntents
from explorer.controller import Controller
from explorer.edit_intents import EditIntents
from explorer.file_intents import FileIntents
from explorer.import_intents import ImportIntents
from explorer.testing import intent


def test_the_controller_composes_intent_objects():
    ctl = Controller(worker=None)
    assert Controller.__mro__ == (Controller, object)
    for name, cls in (("camera", CameraIntents), ("files", FileIntents), ("imports", ImportIntents),
                      ("edits", EditIntents)):
        obj = getattr(ctl, name)
        assert type(obj) is cls and obj.host is ctl, name
    assert ctl.files.imports is ctl.imports and ctl.files.edits is ctl.edits


def test_every_attribute_is_declared_in_init(tmp_path):
    """Using the intents adds no attribute to the controller or to any intent object."""
    ctl = Controller(worker=None)
    objects = {"ctl": ctl, "camera": ctl.camera, "files": ctl.files, "imports": ctl.imports, "edits": ctl.edits}
    before = {k: set(vars(o)) for k, o in objects.items()}
    ctl.update(0.1)
    ctl.set_psi(0.3)
    ctl.set_crowd(n=4)
    ctl.set_style(follow=False)
    ctl.camera.reset()
    ctl.camera.orbit(10, 5)
    ctl.imports.set_options(method="optimisation", encoder="", steps=50)
    ctl.imports.import_bvh("")
    ctl.imports.use("A")
    ctl.imports.clear()
    ctl.edits.set_step("root_speed", 0.5)
    ctl.edits.set_slots(1, 3)
    ctl.edits.select_direction("root_speed")
    ctl.edits.reset_steps()
    ctl.edits.compute_directions()
    path = ctl.files.save_state(tmp_path / "s.json")
    assert ctl.files.load_state(path)
    ctl.files.export_bvh(tmp_path / "m.bvh")
    ctl.update(0.1)
    assert {k: set(vars(o)) for k, o in objects.items()} == before
    assert ctl.imports.method == "optimisation" and ctl.imports.opt_steps == 50
    assert any("type the path" in e for e in ctl.errors) and any("nothing to export" in e for e in ctl.errors)


def test_script_steps_reach_intents_by_dotted_name():
    ctl = Controller(worker=None)
    intent(ctl, "set_crowd")(n=3)
    assert ctl.state.crowd.n == 3
    intent(ctl, "edits.set_step")("root_speed", 0.25)
    assert ctl.state.edit.steps == {"root_speed": 0.25}
    assert intent(ctl, "imports.import_bvh") == ctl.imports.import_bvh
    for bad in ("nope", "imports.nope", "_spec", "imports._version", "imports..use", "state"):
        with pytest.raises(KeyError):
            intent(ctl, bad)
