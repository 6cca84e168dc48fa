"""The object a dataset shows and a model was trained for: its keypoints, wireframe,
size and (for rendering) its mesh.

Every stage takes a :class:`Spacecraft` instead of assuming Tango. It travels as
``spacecraft.json`` beside the data (``satpose render`` writes it), in the run
folder, in the model card and in the ONNX export; a folder without one holds Tango,
so datasets and runs made before the file existed read as they always did.
"""

from satpose.spacecraft.builtin import BUILTIN, builtin, builtin_names
from satpose.spacecraft.target import (
    SPACECRAFT_FILE,
    Spacecraft,
    check_same_spacecraft,
    read_spacecraft,
    write_spacecraft,
)

__all__ = [
    "BUILTIN",
    "SPACECRAFT_FILE",
    "Spacecraft",
    "builtin",
    "builtin_names",
    "check_same_spacecraft",
    "read_spacecraft",
    "write_spacecraft",
]
