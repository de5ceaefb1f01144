"""Measuring predictions: the metrics of peers.md (:mod:`stride.evaluation.metrics`), ``stride
evaluate`` and its reports (:mod:`stride.evaluation.report`), plots (:mod:`stride.evaluation.plots`)
and the feet clean-up evaluation (:mod:`stride.evaluation.feet`)."""
