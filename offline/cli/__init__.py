"""The offline `l2d` commands (corpus, train, eval, synth), registered through the
`learn2dance.commands` entry points.
"""
