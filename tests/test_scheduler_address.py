"""Issue 30: a ``library build --scheduler`` address that is not SCHEME://HOST:PORT is refused at
the door, exit 2 with one line naming --scheduler, before any folder is made or a connection
tried (it was a ValueError traceback from distributed)."""

import pytest

from quadhzd.errors import OptionsError
from quadhzd.library import build
from quadhzd.library.build import check_scheduler

from clicontract import assert_one_line_error, run, snapshot

BAD = [("garbage", "HOST:PORT"), ("foo://bar:1", "unknown scheme 'foo'"),
       ("inproc://x", "unknown scheme 'inproc'"), ("tcp://host:0", "port 1 to 65535"),
       ("tcp://host:99999", "port 1 to 65535"), ("tcp://:8786", "HOST:PORT"), ("", "expected"),
       ("tcp://host:87a6", "HOST:PORT"), ("tcp://host:8786\n", "expected"),
       ("tcp://a/b:1", "HOST:PORT")]


@pytest.mark.parametrize("address, needle", BAD, ids=[repr(a) for a, _ in BAD])
def test_a_bad_scheduler_address_is_one_line_and_writes_nothing(tmp_path, address, needle):
    before = snapshot(tmp_path)
    code, out, err = run(["library", "build", "-o", "lib", "--speeds", "0.5", "--nodes", "4",
                          "--scheduler", address], tmp_path)
    assert_one_line_error(code, err, "--scheduler", needle)
    assert not (tmp_path / "lib").exists()
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "127.0.0.1:8786", "tls://sched.example:443",
                                     "tcp://[::1]:8786", "ws://h:1"])
def test_good_addresses_pass(address):
    assert check_scheduler(address) == address


def test_the_library_call_refuses_it_before_making_the_folder(tmp_path):
    with pytest.raises(OptionsError, match="unknown scheme") as info:
        build(tmp_path / "lib", speeds=[0.5], scheduler="foo://bar:1")
    assert info.value.field == "scheduler" and not (tmp_path / "lib").exists()
