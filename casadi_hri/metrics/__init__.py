"""The evaluation metrics of ../shared/PROTOCOL.md, one module a family: :mod:`.paper` (Dst, Vis, Leg,
Leg-goal, Nom, Lat: Table I), :mod:`.continuous` (separation statistics, intrusion, gaze, task time),
:mod:`.safety` (the monitor's), :mod:`.paper_files` (the paper's stored outputs) and :mod:`.checks`."""
