"""gear_dynamics_ros: the Sondkar & Kahraman (2013) double-helical planetary gear model.

The model core (parameters, gearset, assembly, modal, forced, kinematics, model) is plain
numpy/scipy with no ROS import; the ROS node, MCAP logger, rerun stream and replay tool are
thin layers over it.
"""

__version__ = "0.1.0"


def __getattr__(name):
    # lazy, so that `import gear_dynamics_ros.node` does not pay for the model imports twice
    if name == "GearSetModel":
        from .model import GearSetModel

        return GearSetModel
    if name == "load_gearset":
        from .gearset import load_gearset

        return load_gearset
    raise AttributeError(name)
