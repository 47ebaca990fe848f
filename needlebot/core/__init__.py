"""What every stage shares: the exception tree (:mod:`.errors`), experiment files as typed
dataclasses (:mod:`.config`, :mod:`.tomllines`), the one checker of numeric settings
(:mod:`.checks`), the limits (:mod:`.limits`), user plug-ins (:mod:`.plugins`), the one atomic
writer (:mod:`.atomic`) and the shipped files (:mod:`.resources`)."""
