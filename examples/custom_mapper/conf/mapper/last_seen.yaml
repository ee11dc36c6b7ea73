# The last-seen mapper (examples/custom_mapper/last_seen.py): targets stay where a robot saw them.
_target_: last_seen.LastSeenMapper  # the class; its module registers the mapper when imported
name: last_seen  # registry key (d2coplan.mappers.MAPPERS)
