"""What every stage shares: the exception tree (:mod:`.errors`), experiment files as typed
dataclasses (:mod:`.config`, :mod:`.tomllines`), range checks (:mod:`.checks`), the limits
(:mod:`.limits`), the one atomic writer (:mod:`.atomic`) and the shipped files
(:mod:`.resources`)."""
