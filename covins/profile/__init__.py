"""PROFGEN-class flight-profile generator.

>>> from covins.profile import load_mission, fly
>>> flight = fly(load_mission("c130a"))
>>> traj = flight.sample([0.0, 100.0])
"""

from covins.profile.generator import Flight, fly, plan_phases
from covins.profile.mission import MANEUVERS, Mission, Segment, Start
from covins.profile.missionfile import builtin_missions, load_mission, mission_from_dict
from covins.profile.trajectory import Trajectory

__all__ = ["Flight", "fly", "plan_phases", "MANEUVERS", "Mission", "Segment", "Start",
           "builtin_missions", "load_mission", "mission_from_dict", "Trajectory"]
