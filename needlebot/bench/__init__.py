"""``needlebot bench``: real-time factors, solver timings and rendering speed (:mod:`.suite`),
and their report (:mod:`.report`)."""
