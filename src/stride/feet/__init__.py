"""The feet: contact detection (:mod:`stride.feet.contacts`), the foot-locking baselines
(:mod:`stride.feet.footlock`) and the clean-up of planted feet and flight phases
(:mod:`stride.feet.cleanup`)."""
