"""The built-in dense two-lane scene (the embedded default of ``platoonlc demo``).

Three CAVs drive close together in the Original Lane (OL) amid dense traffic in both lanes.
The Target Lane (TL) gaps are about 22 m centre to centre: wide enough for one CAV
(2 d_safe ~ 13.4 m) but not for three at once (~ 27 m including the platoon's own length),
so the passive baseline never finds a simultaneous opening, while the facilitator can.
The queues reach far ahead and behind so that traffic surrounds the platoon for the whole
run. Everything is deterministic.
"""

from __future__ import annotations

from platoonlc.scenarios.scene import CAV_BODY, Scene, VehicleSpec

#: NPC lengths, cycled [m] (passenger cars and one van).
NPC_LENGTHS = (4.6, 4.3, 5.0, 4.8, 4.4, 6.2, 4.5)
NPC_WIDTH = 1.9  #: [m]
V_DES = 25.0  #: desired speed of everyone [m/s] (free-flow speed of the road)
OL_SPEED = 14.0  #: initial OL speed [m/s]
TL_SPEED = 13.5  #: initial TL speed [m/s]
SPACING = 22.0  #: centre-to-centre spacing of the NPC queues [m]
CAV_SPACING = 7.5  #: centre-to-centre spacing inside the platoon [m]
FACILITATOR_S = 300.0  #: position of CAV 1 [m]
OL_LEADER_GAP = 24.0  #: CAV 1 to the OL leader, centre to centre [m]
TL_PHASE = 6.0  #: offset of the TL queue against the facilitator [m]
N_AHEAD = 28  #: NPCs ahead of the platoon, per lane
N_BEHIND = 12  #: NPCs behind the platoon, per lane


def builtin_scene(n_cavs: int = 3) -> Scene:
    """The dense scene described in the module docstring."""
    vehicles: list[VehicleSpec] = []
    vid = 1

    def add(role, idx, lane, s, v, length, width):
        nonlocal vid
        vehicles.append(VehicleSpec(vid, role, idx, lane, round(s, 3), v, length, width))
        vid += 1

    cav_s = [FACILITATOR_S - i * CAV_SPACING for i in range(n_cavs)]
    for i, s in enumerate(cav_s):
        add("cav", i + 1, "OL", s, OL_SPEED, *CAV_BODY)
    k = 0
    for j in range(N_AHEAD):
        length = NPC_LENGTHS[k % len(NPC_LENGTHS)]
        add("npc", None, "OL", FACILITATOR_S + OL_LEADER_GAP + j * SPACING,
            OL_SPEED + 0.1 * (j % 3), length, NPC_WIDTH)
        k += 1
    for j in range(N_BEHIND):
        length = NPC_LENGTHS[k % len(NPC_LENGTHS)]
        add("npc", None, "OL", cav_s[-1] - (j + 1) * SPACING, OL_SPEED, length, NPC_WIDTH)
        k += 1
    for j in range(-N_BEHIND - 1, N_AHEAD):
        length = NPC_LENGTHS[k % len(NPC_LENGTHS)]
        add("npc", None, "TL", FACILITATOR_S + TL_PHASE + j * SPACING,
            TL_SPEED + 0.1 * (j % 2), length, NPC_WIDTH)
        k += 1
    return Scene(id="builtin-dense", source="builtin", v_des=V_DES, vehicles=tuple(vehicles))
