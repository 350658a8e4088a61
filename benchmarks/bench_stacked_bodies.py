"""Whether the policy's and the critic's bodies run faster stacked into one batched pass.

    python benchmarks/bench_stacked_bodies.py [--repeats 15] [--batch 6000] [--hidden 128]

With ``model.critic=separate`` the critic has an encoder and GNN of the policy's architecture
with their own parameters, so a minibatch step runs two bodies of the same shapes. Stacking
their weights (``[2, G, in, out]`` instead of two ``[G, in, out]``) would run each layer as one
product of twice the batch instead of two. This times one minibatch's forward and backward of
the body (encoder, edge encoder, a linear message over the full graph, and the self map, as
``models/gnn.py`` computes them for two agents) and both heads, three ways, alternating in one
process: two bodies as the model runs them, the two stacked, and one body (the shared critic,
the floor). Per layer form: G = 1 (gppo) and G = 2 (hetgppo). One thread. The layers here are
written out with plain tensors, since the model's ``AgentLinear`` has no stack dimension.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hetmarl.machine import describe

AGENTS, OBS, EDGE, EDGE_HIDDEN, ACT = 2, 4, 5, 32, 2


def layer(stack: int, groups: int, fan_in: int, fan_out: int) -> tuple[torch.Tensor, torch.Tensor]:
    weight = (torch.randn(stack, groups, fan_in, fan_out) / fan_in**0.5).requires_grad_()
    return weight, torch.zeros(stack, groups, 1, fan_out, requires_grad=True)


def product(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x [S, ..., A, in] @ weight[s, g(a)] + bias[s, g(a)]``, one batched product over S (and A)."""
    stack, groups, fan_in, fan_out = weight.shape
    if groups == 1:
        y = torch.baddbmm(bias[:, 0], x.reshape(stack, -1, fan_in), weight[:, 0])
        return y.reshape(*x.shape[:-1], fan_out)
    lead = x.shape[1:-2]
    xa = x.reshape(stack, -1, AGENTS, fan_in).transpose(1, 2).reshape(stack * AGENTS, -1, fan_in)
    y = torch.baddbmm(bias.reshape(stack * AGENTS, 1, fan_out), xa, weight.reshape(stack * AGENTS, fan_in, fan_out))
    return y.reshape(stack, AGENTS, -1, fan_out).transpose(1, 2).reshape(stack, *lead, AGENTS, fan_out)


class Body:
    """Encoder, edge encoder, linear message and self map, ``stack`` of them side by side."""

    def __init__(self, stack: int, groups: int, hidden: int):
        self.stack = stack
        self.encoder = layer(stack, groups, OBS, hidden)
        self.edge = layer(stack, groups, EDGE, EDGE_HIDDEN)
        self.message = layer(stack, groups, hidden + EDGE_HIDDEN, hidden)
        self.own = layer(stack, groups, hidden, hidden)

    def __call__(self, nodes: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
        z = torch.relu(product(nodes.expand(self.stack, *nodes.shape), *self.encoder))
        receiver_first = edges.transpose(-3, -2)
        e = torch.relu(product(receiver_first.expand(self.stack, *receiver_first.shape), *self.edge)).transpose(-3, -2)
        others = z.sum(-2, keepdim=True) - z  # the full graph: every other agent's z
        messages = product(torch.cat([others, e.sum(-2)], dim=-1), *self.message)
        return torch.relu(product(z, *self.own) + messages)


class Head:
    def __init__(self, groups: int, hidden: int, out: int):
        self.first, self.last = layer(1, groups, hidden, hidden), layer(1, groups, hidden, out)

    def __call__(self, h: torch.Tensor) -> torch.Tensor:
        return product(torch.relu(product(h, *self.first)), *self.last)


def medians(groups: int, hidden: int, batch: int, repeats: int) -> dict[str, float]:
    """Median milliseconds of one forward and backward in each form, the forms alternating."""
    nodes, edges = torch.randn(batch, AGENTS, OBS), torch.randn(batch, AGENTS, AGENTS - 1, EDGE)
    policy, critic, stacked = Body(1, groups, hidden), Body(1, groups, hidden), Body(2, groups, hidden)
    policy_head, value_head = Head(groups, hidden, 2 * ACT), Head(groups, hidden, 1)

    def two_bodies() -> None:
        (policy_head(policy(nodes, edges)).sum() + value_head(critic(nodes, edges)).sum()).backward()

    def stacked_bodies() -> None:
        h = stacked(nodes, edges)
        (policy_head(h[0:1]).sum() + value_head(h[1:2]).sum()).backward()

    def one_body() -> None:
        h = policy(nodes, edges)
        (policy_head(h).sum() + value_head(h).sum()).backward()

    forms = {"two bodies": two_bodies, "stacked": stacked_bodies, "one body": one_body}
    times: dict[str, list[float]] = {k: [] for k in forms}
    for _ in range(repeats + 2):
        for key, step in forms.items():
            start = time.perf_counter()
            step()
            times[key].append(time.perf_counter() - start)
    return {k: statistics.median(v[2:]) * 1e3 for k, v in times.items()}  # the first two warm up


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--batch", type=int, default=6000, help="team samples per minibatch (fast preset: 6000)")
    parser.add_argument("--hidden", type=int, default=128)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    print(describe())
    print(f"minibatch {args.batch} x {AGENTS} agents, width {args.hidden}, relu, one thread; forward and backward")
    for groups, name in ((1, "gppo"), (AGENTS, "hetgppo")):
        ms = medians(groups, args.hidden, args.batch, args.repeats)
        print(
            f"{name}: two bodies {ms['two bodies']:.1f} ms, stacked {ms['stacked']:.1f} ms "
            f"({ms['stacked'] / ms['two bodies']:.2f} x), one body {ms['one body']:.1f} ms "
            f"({ms['one body'] / ms['two bodies']:.2f} x)"
        )


if __name__ == "__main__":
    main()
