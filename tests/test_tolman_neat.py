"""NEAT nets in the batch engine (khepera_batch.neat_net): the compiled kernel against
neat-python's own RecurrentNetwork on the same genomes (grown with hidden nodes and
recurrent links), and the fused episode loop against a Python rollout of those nets."""

import pathlib
import random

import neat
import numpy as np
import pytest

from khepera_batch import BatchEngine, TolmanFd, rollout
from khepera_batch.neat_net import compile_nets, nets_args, run_nets, run_neat_episodes
from khepera_common.tolman import Comb

import khepera_experiments

CFG = pathlib.Path(khepera_experiments.__file__).parent / "config" / "neat_tolman.cfg"


def grown_genomes(n=12, mutations=40, seed=0):
    """Genomes of the Tolman config mutated hard: hidden nodes, recurrent and self links,
    disabled links, nodes whose inputs are gone."""
    cfg = neat.Config(
        neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet, neat.DefaultStagnation, str(CFG)
    )
    gc = cfg.genome_config
    gc.node_add_prob, gc.conn_add_prob, gc.conn_delete_prob, gc.node_delete_prob = 0.5, 0.8, 0.1, 0.05
    random.seed(seed)
    pop = neat.Population(cfg, seed=seed)
    genomes = list(pop.population.values())[:n]
    for g in genomes:
        for _ in range(mutations):
            g.mutate(gc)
    return genomes, cfg


@pytest.fixture(scope="module")
def grown():
    return grown_genomes()


def test_the_grown_nets_are_recurrent_with_hidden_nodes(grown):
    genomes, cfg = grown
    nets = compile_nets(genomes, cfg)
    assert (nets.n_hidden() > 3).all()
    recurrent = 0
    for g in genomes:
        keys = [k for k, c in g.connections.items() if c.enabled]
        recurrent += any(i == o for i, o in keys) or any((o, i) in keys for i, o in keys)
    assert recurrent > 0


def test_kernel_outputs_equal_neat_pythons_recurrent_network(grown):
    genomes, cfg = grown
    nets = compile_nets(genomes, cfg)
    U = np.random.default_rng(3).uniform(0, 1, (60, 8))
    for g, genome in enumerate(genomes):
        ref = neat.nn.RecurrentNetwork.create(genome, cfg)
        expect = np.array([ref.activate(list(u)) for u in U])
        got = run_nets(g, U, *nets_args(nets))
        assert np.abs(got - expect).max() <= 1e-9
        assert np.abs(expect).max() > 0.1  # the nets do something


class NeatPolicy:
    """Reference: one neat-python RecurrentNetwork per robot, stepped from Python."""

    def __init__(self, genomes, cfg, in_scale=1 / 1023, out_scale=40.0):
        self.nets = [neat.nn.RecurrentNetwork.create(g, cfg) for g in genomes]
        self.in_scale, self.out_scale = in_scale, out_scale

    def reset(self):
        for n in self.nets:
            n.reset()

    def step(self, proximity):
        u = np.asarray(proximity, dtype=float) * self.in_scale
        return np.rint(self.out_scale * np.array([net.activate(list(x)) for net, x in zip(self.nets, u)]))


def test_fused_loop_equals_a_rollout_of_neat_pythons_nets(grown):
    genomes, cfg = grown
    comb = Comb(0.2, 0.3)
    fit = TolmanFd(comb.entry, comb.target)
    nets = compile_nets(genomes, cfg, out_scale=40.0)
    seeds = np.arange(len(genomes)).reshape(-1, 1) + 100
    res = run_neat_episodes(
        comb.world(), nets, epochs=1, steps=120, fitness=fit, seeds=seeds, terminate_on_contact=False
    )
    eng = BatchEngine(comb.world(), n_robots=len(genomes), seeds=seeds.reshape(-1))
    f_ref, stats = rollout(eng, NeatPolicy(genomes, cfg), 120, fit)
    assert np.allclose(res.stats.final_pose, stats.final_pose, atol=1e-9, rtol=0)
    assert np.allclose(res.fitness, f_ref, atol=1e-9, rtol=0)
    assert np.ptp(res.stats.final_pose[:, 0]) > 0.05  # the robots went different ways


def test_only_tanh_and_sum_compile(grown):
    genomes, cfg = grown
    g = genomes[0]
    node = next(iter(g.nodes.values()))
    old = node.activation
    node.activation = "sigmoid"
    try:
        with pytest.raises(ValueError, match="only tanh and sum"):
            compile_nets([g], cfg)
    finally:
        node.activation = old
