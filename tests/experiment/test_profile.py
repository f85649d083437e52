"""The parts of ``platoonlc profile``."""

from platoonlc.config import SOLVERS
from platoonlc.experiment.profile import _parts
from platoonlc.planning.backends import IpoptBackend, RTIBackend


def test_no_part_counts_a_call_inside_another_of_its_functions_twice():
    # The fast backend hands its rescues to IPOPT inside RTIBackend.solve: with both in
    # the backend part, a rescue's time counted twice (1.2 s of a 3-scene profile).
    for solver in SOLVERS:
        parts = {label: funcs for label, _, funcs in _parts(solver)}
        assert parts["backend"] == ([RTIBackend.solve] if solver == "fast"
                                    else [IpoptBackend.solve])
