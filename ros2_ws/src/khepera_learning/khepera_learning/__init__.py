"""khepera_learning: the learning core shared by the chapter 3, 4 and 5 work (pure numpy + pycma).

Modules: ffnn (feed-forward nets, back-propagation), esn (Echo State Networks, readout by
linear regression), mpl, cmaes (CMA-ES / sep-CMA-ES through pycma), model_io (.npz model
files, never pickled), backends and campaign (many independent runs, checkpoints, resume).
See README.md.
"""
