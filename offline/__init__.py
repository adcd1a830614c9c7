"""learn2dance.offline: corpora, training of the four models, synthesis and evaluation."""
