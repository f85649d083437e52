"""platoonlc: cooperative lane changes of CAV platoons with a facilitator.

Reference implementation of Kim & Borrelli, "Facilitating Cooperative and Distributed
Multi-Vehicle Lane Change Maneuvers": distributed MPC path planners (kinematic bicycle in a
Frenet frame, CasADi + IPOPT), a finite-state machine per CAV, V2V plan sharing, and
Enhanced-IDM surrounding traffic.

The API reference (``make docs``, pdoc) renders this page with the README below it.

.. include:: ../../README.md
"""

__version__ = "0.1.0"
