"""InterPetMoGen training side of ipet.

Today: readers for the ipet session layout (:mod:`ipmg.data`) and an independent NumPy
implementation of the camera model (:mod:`ipmg.camera`) used to cross-check the Rust code.
"""

__version__ = "0.1.0"
