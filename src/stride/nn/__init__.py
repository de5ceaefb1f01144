"""The networks (:mod:`stride.nn.model`), the training cache (:mod:`stride.nn.dataset`), training
(:mod:`stride.nn.train`, options in :mod:`stride.nn.config`), ONNX export (:mod:`stride.nn.export`)
and where model files live (:mod:`stride.nn.files`).

Importing this package needs no PyTorch; :mod:`stride.nn.model`, :mod:`stride.nn.train` and
:mod:`stride.nn.export` do (the ``train`` extra).
"""
