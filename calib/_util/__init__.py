"""Helpers every layer uses and no user needs: safe input files (:mod:`.files`), outputs written
atomically and only over what calib wrote (:mod:`.output`), progress on stderr (:mod:`.progress`),
lengths for people (:mod:`.text`) and lazy public names (:mod:`.lazy`). Nothing here is public."""

__all__: list[str] = []
