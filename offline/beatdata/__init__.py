"""Beat / downbeat training and evaluation material: the dev / test split
(:mod:`~learn2dance.offline.beatdata.split`), rendering of music21 scores with exact
beats (:mod:`~learn2dance.offline.beatdata.scores`), audio augmentation
(:mod:`~learn2dance.offline.beatdata.augment`) and the set builder
(:mod:`~learn2dance.offline.beatdata.build`, ``python -m learn2dance.offline.beatdata.build``).
"""
