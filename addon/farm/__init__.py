"""Farm jobs: a batch manifest expanded into independent ``multilayer-skin`` tasks (:mod:`.manifest`), each run
idempotently (:mod:`.tasks`), merged back (:mod:`.merge`), and written as an Open Job Description template or a
Flamenco job type (:mod:`.openjd`, ``flamenco/``). Blender-free: a render task is a ``multilayer-skin render``
command like any other."""
