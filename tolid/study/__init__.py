"""The controlled cross-sensor study (``tolid study``): same scenes, several rigs, pretraining against
random initialisation.

Modules, each depending only on those before it: :mod:`.bootstrap` (scene-level bootstrap intervals),
:mod:`.sensor_distance` (how far apart two rigs' LiDARs are), :mod:`.robustness` (Robo3D's CE, RR, mCE
and mRR under adverse conditions), :mod:`.results` (:class:`StudyResult`),
:mod:`.report` (``report.md`` and figures from a result), :mod:`.study` (runs a study: corpora,
pretraining, probe matrix, then the report) and :mod:`.cli` (the command). Nothing is imported here, so
importing a light module (the report, the bootstrap) does not load the training stack.
"""
