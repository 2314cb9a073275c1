"""InterPetMoGen training side of ipet.

Readers for the session layout (:mod:`ipmg.data`, :mod:`ipmg.camera`), feature extraction
(:mod:`ipmg.features`, :mod:`ipmg.windows`, :mod:`ipmg.bvh`), the tokenizers and the IPMG GPT
(:mod:`ipmg.models`, :mod:`ipmg.system`), training (:mod:`ipmg.train`) and the ONNX /
TorchScript bundle (:mod:`ipmg.export`, :mod:`ipmg.onnx_sample`). CLI: :mod:`ipmg.cli`.
"""

__version__ = "0.2.0"
