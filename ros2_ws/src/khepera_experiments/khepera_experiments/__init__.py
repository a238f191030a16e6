"""The thesis' experiments, one command each (chapter 3: anticipation and correction;
chapter 5: the Tolman comb), on khepera_learning's campaign runner and khepera_sim's
batch engine. Each command writes a results folder: a markdown table beside the
thesis' numbers, the raw results (.npz / JSON) and PNG plots."""
