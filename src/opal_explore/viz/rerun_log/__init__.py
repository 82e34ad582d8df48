"""Watch a run in rerun: a live 3D view or an .rrd recording of a mission, or of a run folder.

One entity tree, on two timelines, ``sim_time`` (simulated seconds, T_elapsed) and
``travelled_cm`` (travelled distance, centimetres):

    world/map/occupied/<i>_<j> belief map: occupied voxel centres, slate (floor) to pale stone
                               (top), one entity per 2.4 m column tile (changed tiles re-sent)
    world/map/ceiling/<i>_<j>  occupied voxels with free space a metre under them (not in the
                               default 3D view, which they would close from above; sent at
                               decisions and at the end)
    world/frontiers/<i>_<j>    frontier cells, coloured by cluster id (class id = frontier id),
                               one entity per 4.8 m column tile
    world/viewpoints           each active frontier's best viewpoint, labelled with its id
    world/drone                the drone's pose; world/drone/camera: pinhole, depth, rgb
    world/trace/<k>            executed trace, white, in strips of 400 frames
    world/plan                 planned path (waypoints) of the last decision
    world/pans                 where the drone panned
    world/decision/vicinity    the vicinity sphere r_v around the decision pose
    world/decision/frontiers   every frontier the decision record lists (a_f, cluster colour)
    world/decision/candidates  the candidate set V (a_f, labelled id: planner cost)
    world/decision/chosen      the chosen frontier's average and its viewpoint
    world/scene                ground-truth occupancy (off by default)
    decisions                  one text event per decisions.jsonl line (the decision record)
    slab                       top-down map slab at the drone's height, at each decision
    plots/coverage             coverage %, every frame

:class:`RerunLogger` is a :class:`~opal_explore.sim.mission.MissionObserver`; the heavy
entities (map, frontiers, depth, rgb, trace) are logged every ``log_every`` frames, at decisions,
and at the end, each log sending only what changed, from a logging thread beside the mission.
:func:`replay_run` rebuilds what a run folder holds (trajectory, coverage, decisions with their
frontiers, candidates, choice and planned path, final map) without simulating, and renders the
depth and RGB frames again from the run's scene when it is given. rerun is the extra ``[viz]``.

The package, one job a module: ``stream`` (where the recording goes), ``entities`` (paths,
timelines, colours, blueprint), ``records`` (what one frame, pan or decision sends), ``tiles``
(the map, frontiers and trace sent as they change), ``live`` (the observer and its thread),
``replay`` (a run folder).
"""

from opal_explore.viz.rerun_log.live import RerunLogger
from opal_explore.viz.rerun_log.replay import replay_run
from opal_explore.viz.rerun_log.stream import open_stream, require_rerun, web_viewer_url
from opal_explore.viz.rerun_log.tiles import MapTiles

__all__ = ["MapTiles", "RerunLogger", "open_stream", "replay_run", "require_rerun", "web_viewer_url"]
