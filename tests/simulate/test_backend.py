"""libLLVM detection: the versions Mitsuba's CPU variant needs, and the message when it is missing."""

import pytest

from gamut.errors import BackendError
from gamut.simulate import backend


@pytest.mark.parametrize(
    ("name", "version"),
    [("libLLVM-19.so", 19), ("libLLVM.so.19.1", 19), ("libLLVM-15.so.1", 15), ("libLLVM-14.0.6.so.1", 14), ("libfoo.so", None)],
)
def test_version_from_file_name(name, version):
    assert backend._llvm_version(f"/usr/lib/x86_64-linux-gnu/{name}") == version


def test_too_old_library_is_refused_with_the_fix(monkeypatch, tmp_path):
    old = tmp_path / "libLLVM-15.so"
    old.write_bytes(b"")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(old))
    with pytest.raises(BackendError, match="apt-get install -y libllvm19"):
        backend.configure_libllvm()


def test_missing_library_is_refused_with_the_fix(monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(backend, "_SEARCH", ("/nonexistent",))
    with pytest.raises(BackendError, match="libllvm19"):
        backend.configure_libllvm()


def test_a_new_enough_library_is_found_on_this_machine(monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    path = backend.configure_libllvm()
    assert path is not None and backend._llvm_version(path) >= backend.MIN_LLVM
