"""Importing FMI 2.0 and 3.0 co-simulation FMUs with fmpy: the layer the master algorithms use.

- :mod:`.check`: what makes an FMU file unusable here, without loading anything from it (:func:`check_fmu`).
- :mod:`.extraction`: the folders FMUs are extracted into, deleted at the latest when the process exits.
- :mod:`.model`: :class:`FmuModel`, one FMU file (its model description, and its folder while instances need it).
- :mod:`.instance`: :class:`FmuInstance`, one instance driven through fmpy, every failing call an :class:`FmuError`.
- :mod:`.arrays`, :mod:`.instance3`: FMI 3.0 arrays as ``name[i]`` scalars, and :class:`Fmu3Instance` with
  :class:`FmuInstance`'s methods (:func:`open_instance` picks one by the model's FMI version).
"""

from ..errors import FmuError, FmuFileError
from .check import check_fmu
from .extraction import remove_extracted_folders
from .instance import STATUS_NAMES, FmuInstance, RealBatch
from .instance3 import Fmu3Instance, open_instance
from .model import FmuModel

__all__ = ["FmuError", "FmuFileError", "FmuModel", "FmuInstance", "Fmu3Instance", "open_instance", "RealBatch", "STATUS_NAMES",
           "check_fmu", "remove_extracted_folders"]
