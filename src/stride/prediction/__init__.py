"""From pose to trajectory: the network runner, windows, ensemble and integration, writing the
result back (:mod:`stride.prediction.core`), the fusion with the feet (:mod:`stride.prediction.fusion`)
and live prediction frame by frame (:mod:`stride.prediction.streaming`)."""
