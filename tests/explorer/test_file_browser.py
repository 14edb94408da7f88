"""The built-in file chooser's logic on a real folder tree (no GL, no window)."""
import pytest

from explorer.file_browser import FileBrowser


@pytest.fixture()
def tree(tmp_path):
    (tmp_path / "clips").mkdir()
    (tmp_path / "Beta").mkdir()
    (tmp_path / ".hidden").mkdir()
    for name in ("walk.bvh", "Run.BVH", "notes.txt", ".secret.bvh"):
        (tmp_path / name).write_text("x")
    (tmp_path / "clips" / "jump.bvh").write_text("x")
    return tmp_path


def names(fb):
    return [e.name for e in fb.entries]


def test_lists_folders_first_then_matching_files_case_insensitively(tree):
    fb = FileBrowser("import", "open", (".bvh",), cwd=tree)
    assert names(fb) == ["Beta", "clips", "Run.BVH", "walk.bvh"]
    fb.show_hidden = True
    fb.refresh()
    assert names(fb) == [".hidden", "Beta", "clips", ".secret.bvh", "Run.BVH", "walk.bvh"]
    assert FileBrowser("any", "open", (), cwd=tree).matches("notes.txt")


def test_navigate_and_open(tree):
    fb = FileBrowser("import", "open", (".bvh",), cwd=tree)
    assert fb.activate(next(e for e in fb.entries if e.name == "clips")) is None
    assert fb.cwd == (tree / "clips").resolve() and names(fb) == ["jump.bvh"]
    picked = fb.activate(fb.entries[0])
    assert picked == (tree / "clips" / "jump.bvh") and fb.filename == "jump.bvh"
    assert fb.confirm() == (tree / "clips" / "jump.bvh").resolve()
    fb.up()
    assert fb.cwd == tree.resolve()


def test_starts_beside_a_typed_file_or_in_its_nearest_existing_folder(tree):
    fb = FileBrowser("import", "open", (".bvh",), cwd=tree / "walk.bvh")
    assert fb.cwd == tree.resolve() and fb.filename == "walk.bvh"
    fb = FileBrowser("bvh", "save", (".bvh",), cwd=tree / "gone" / "deeper" / "out.bvh")
    assert fb.cwd == tree.resolve()


def test_open_refuses_missing_and_wrong_files_with_a_message(tree):
    fb = FileBrowser("import", "open", (".bvh",), cwd=tree)
    assert fb.confirm() is None and fb.error == "choose a file"
    fb.filename = "nope.bvh"
    assert fb.confirm() is None and "no such file" in fb.error and "nope.bvh" in fb.error
    fb.filename = "notes.txt"
    assert fb.confirm() is None and "expected .bvh" in fb.error
    fb.go(tree / "walk.bvh")
    assert "not a folder" in fb.error and fb.cwd == tree.resolve()


def test_save_appends_the_extension_and_checks_the_folder(tree):
    fb = FileBrowser("state", "save", (".json",), cwd=tree)
    assert fb.confirm() is None and fb.error == "type a file name"
    fb.filename = "session"
    assert fb.confirm() == (tree / "session.json").resolve()
    fb.filename = "clips/take.JSON"
    assert fb.confirm() == (tree / "clips" / "take.JSON").resolve()
    (tree / "kept.json").write_text("{}")
    fb.filename = "kept"
    assert fb.confirm() is None and "exists" in fb.error and "again" in fb.error  # warned first
    assert fb.confirm() == (tree / "kept.json").resolve()                       # then replaced
    fb.filename = "missing/x.json"
    assert fb.confirm() is None and "no such folder" in fb.error
    fb.filename = "clips"
    fb.extensions = ()
    assert fb.confirm() is None and "is a folder" in fb.error


def test_a_folder_that_vanished_gives_an_error_not_a_crash(tree):
    gone = tree / "gone"
    gone.mkdir()
    fb = FileBrowser("import", "open", (".bvh",), cwd=gone)
    gone.rmdir()
    fb.refresh()
    assert fb.entries == [] and "cannot list" in fb.error and "gone" in fb.error


def test_rejects_an_unknown_mode():
    with pytest.raises(ValueError, match="mode"):
        FileBrowser("x", "browse")
