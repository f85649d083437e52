"""Surrounding traffic: the Enhanced IDM controller and the planner's NPC prediction."""

from platoonlc.traffic.eidm import EIDMParams, eidm_acceleration, idm_acceleration
from platoonlc.traffic.prediction import NPCPrediction, predict_npc

__all__ = ["EIDMParams", "eidm_acceleration", "idm_acceleration", "NPCPrediction", "predict_npc"]
