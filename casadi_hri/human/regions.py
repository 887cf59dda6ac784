"""The ISO/TS 15066:2016 Annex A body regions, which set the permitted transient-contact speed of each body part.

A :class:`~casadi_hri.human.model.HumanModel` declares the region of each of its segments (or points); the monitor
(:mod:`casadi_hri.safety.monitor`) turns a region into its permitted speed.
"""

from __future__ import annotations

# ISO/TS 15066:2016 Annex A, Table A.2 (maximum permissible quasi-static force F [N]) and Table A.3 (effective
# spring constant k [N/mm], effective mass m_H [kg]) per body region. Transient contact allows twice the
# quasi-static force (Table A.2, note to the transient column). Contact with the skull, forehead or face is not
# permitted in transient contact: its permitted speed is 0.
BODY_REGIONS: dict[str, tuple[float, float, float]] = {
    "skull_forehead": (130.0, 150.0, 4.4),
    "neck": (150.0, 50.0, 1.2),
    "back_shoulders": (210.0, 35.0, 40.0),
    "chest": (140.0, 25.0, 40.0),
    "upper_arm_elbow": (150.0, 30.0, 3.0),
    "lower_arm_wrist": (160.0, 40.0, 2.0),
    "hand_finger": (140.0, 75.0, 0.6),
}
NO_CONTACT_REGIONS = ("skull_forehead",)
# A body part whose model declares no region counts as the face: no transient contact permitted (the safe side).
DEFAULT_REGION = "skull_forehead"
