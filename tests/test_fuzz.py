"""The fuzz harness in CI: a few thousand hostile inputs against the session core and the
SITL's receive path, with signing on and off; the long run is `usv-companion fuzz`."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import pytest

from usv_companion.harness.fuzz import Fuzzer

if TYPE_CHECKING:
    from conftest import CliResult


@pytest.mark.parametrize("signed", [True, False], ids=["signing-on", "signing-off"])
def test_fuzz_finds_no_crash_and_reaches_the_handlers(signed: bool) -> None:
    report = Fuzzer(signed=signed, seed=7).run(4000)
    assert report.crashes == 0, report.first_crash
    assert report.inputs == 4000 and 0 < report.rejected < report.inputs
    reasons = set(report.reasons)
    # past the framing and the signature: the decoder's and the sender filter's checks
    assert {"undecodable packet", "timestamp from the future", "position jump"} <= reasons
    assert any(r.endswith("not from the autopilot") for r in reasons)
    assert ("signing: bad signature" in reasons) == signed


def test_fuzz_command(run_cli: Callable[..., CliResult]) -> None:
    r = run_cli("fuzz", "--inputs", "400", "--seed", "3")
    assert r.code == 0, r.out
    lines = [ln for ln in r.out.splitlines() if not ln.startswith(" ")]
    assert lines[0].startswith("signing on: inputs 200, rejected ") and "crashes 0" in lines[0]
    assert lines[1].startswith("signing off: inputs 200, ")
