"""Production lines: inspection plans (:mod:`.plan`), the characteristics every inspection of a plan
yields (:mod:`.characteristics`), the results kept (:mod:`.store`, SQLite) and their trends
(:mod:`.trends`: SPC charts, capability, Nelson alarms; the statistics are :mod:`scanqc.app.production.spc`)."""
