"""A URL store's transport failures told from damage (:mod:`hapose.store.transport`)."""

from __future__ import annotations

from hapose.store.transport import error_phrase, is_transport_error


def _raised_in(module_name: str) -> BaseException:
    """A RuntimeError raised by code of module ``module_name`` (as aiohttp's "inside a task")."""
    namespace = {"__name__": module_name}
    exec("def fail():\n    raise RuntimeError('Timeout context manager should be used inside a task')", namespace)
    try:
        namespace["fail"]()
    except RuntimeError as exc:
        return exc
    raise AssertionError("not raised")


def test_transport_errors_by_type_module_frame_and_cause():
    assert is_transport_error(ConnectionResetError("reset"))
    assert is_transport_error(TimeoutError())
    aiohttp_error = type("ClientPayloadError", (Exception,), {"__module__": "aiohttp.client_exceptions"})
    assert is_transport_error(aiohttp_error("payload"))
    assert is_transport_error(_raised_in("aiohttp.helpers"))
    wrapped = ValueError("codec")
    wrapped.__cause__ = ConnectionError("gone")
    assert is_transport_error(wrapped)
    assert not is_transport_error(ValueError("Stored and computed checksum do not match"))
    assert not is_transport_error(_raised_in("numcodecs.zstd"))
    assert not is_transport_error(None)


def test_a_cycle_of_causes_ends():
    a, b = ValueError("a"), ValueError("b")
    a.__context__, b.__context__ = b, a
    assert not is_transport_error(a)


def test_error_phrase_is_one_line_of_the_first_sentence():
    assert error_phrase(ValueError("Stored and computed checksum do not match. More detail.")) == (
        "ValueError: Stored and computed checksum do not match")
    assert error_phrase(OSError("line one\n  line two")) == "OSError: line one line two"
    assert error_phrase(KeyError()) == "KeyError"
