"""Overcooked with an order only the partner knows: a learned cook and a scripted waiter (the paper's proposed
multi-agent domain).

``gym.make("KitchenOrders-v0")`` — registered by ``envs/__init__.py`` from its domain (``envs/domains/overcooked.py``),
400 steps per episode (Overcooked's standard horizon). Built on the MDP layer of the ``overcooked`` package (a
maintained fork of HumanCompatibleAI's overcooked_ai), not its ``Overcooked`` multi-agent env, whose potential-based
shaping crashes with random actions. The state is the package's ``OvercookedState``; it steps by
``envs/overcooked_fast.py``'s ``KitchenDynamics``, equal to the package's ``get_state_transition`` state for state
and a fraction of its cost (``fast_kitchen=False`` steps with the package's own, which ``tests/test_overcooked.py``
compares it with).
"""

from __future__ import annotations

import functools
import os
from collections import Counter, deque

import gymnasium as gym
import numpy as np
from overcooked.mdp.actions import Action, Direction
from overcooked.mdp.overcooked_mdp import OvercookedGridworld, OvercookedState

from envs.messages import INTENTS
from envs.overcooked_fast import KitchenDynamics, soup_cook_time, soup_is_cooking, soup_is_ready

# The two rooms: the cook (1) on the left with the onion (O) and tomato (T) dispensers, the waiter (2) on the
# right with the dishes (D), the serving window (S) and its own dispensers, mirrored (tomatoes at the top,
# onions at the bottom); the two pots (P) sit in the wall between them. So a pot is quick to fill with onions
# from the cook's side at the top and from the waiter's side at the bottom, and the other way round for
# tomatoes: which pot each should take depends on the order.
LAYOUT = (
    "XXXXXTX",
    "O  P  S",
    "X1 X 2X",
    "T  P  D",
    "XXXXXOX",
)
# the orders (the corpus intents the waiter talks about) and their recipes
RECIPES = {
    "onion": ("onion", "onion", "onion"),
    "tomato": ("tomato", "tomato", "tomato"),
    "mixed": ("onion", "onion", "tomato"),
}
ORDERS = {order: RECIPES[order] for order in INTENTS["overcooked"]}
COOK_TIME = 10  # ticks a full pot cooks
SOUP_REWARD = 20.0  # a delivered soup of the order (Overcooked's standard delivery reward); any other earns 0
PLACEMENT_REWARD = 3.0  # shaping: an ingredient into a pot that the order still needs there (Overcooked's 3)
ACTIONS = (Direction.NORTH, Direction.SOUTH, Direction.EAST, Direction.WEST, Action.STAY, Action.INTERACT)
HELD = (None, "onion", "tomato", "dish", "soup")
ORDER_INGREDIENTS = ("onion", "tomato")
# the observation's one-hots of the cook's facing and of what a player holds, and an empty pot's features, built once
FACING = {d: [float(d == e) for e in Direction.ALL_DIRECTIONS] for d in Direction.ALL_DIRECTIONS}
HOLDING = {held: [float(held == h) for h in HELD] for held in HELD}
NOT_FACING, NOT_HOLDING, EMPTY_POT = [0.0] * len(Direction.ALL_DIRECTIONS), [0.0] * len(HELD), [0.0] * 5


def needs(pot_ingredients, order: str) -> Counter:
    """What a pot still lacks to become ``order``'s soup (an empty Counter when it cannot: it holds something
    else, or is full)."""
    missing = Counter(ORDERS[order]) - Counter(pot_ingredients)
    extra = Counter(pot_ingredients) - Counter(ORDERS[order])
    return Counter() if extra else missing


@functools.cache
def missing_ingredients(pot_ingredients: tuple, order: str) -> tuple:
    """The ingredients ``needs`` lists, sorted (onion first): what the waiter fetches, and what the shaping
    rewards; remembered, as both ask at every step."""
    return tuple(sorted(needs(pot_ingredients, order)))


class KitchenOrdersEnv(gym.Env):
    """
    ## Description
    A two-room Overcooked kitchen. The learned agent is the cook: it fetches onions and tomatoes and fills
    two pots, which the scripted waiter (``Waiter``) empties with a dish and serves. Each episode the
    customers want one soup (``order``: ``onion``, ``tomato`` or ``mixed`` = two onions and a tomato), drawn
    uniformly at reset, and each cook starts on a random cell of its room. Only the waiter knows the order;
    the partner's message tells the cook (``envs.comm``). A soup of the order pays; any other soup earns
    nothing and keeps its pot busy until the waiter takes it away. The waiter has dispensers too: told which
    pot the cook fills (``tell_waiter``; the cook's own messages, ``envs.overcooked_speech``), it fills the
    other one with the order's soup. Until then it only plates and serves.

    ## Action Space
    `Discrete(6)`: north, south, east, west (move, or turn to face a wall or counter), stay, interact (pick up
    from a dispenser, put into a pot). Putting things down on the counters is disabled (it would hide state).

    ## Observation Space
    `Box(0, 1, (29,))`: the cook's position (x, y scaled to [0, 1]), facing (one-hot of 4) and what it holds
    (one-hot of nothing, onion, tomato, dish, soup); the waiter's position and what it holds; for each pot
    (top, bottom) its onions / 3, tomatoes / 3, whether it is cooking, the cooking time left / 10 and whether
    its soup is ready; the share of the episode left. The order is never part of it.

    ## Rewards
    +20 for each soup of the order served, +3 for an ingredient (put in by either cook) into a pot that can
    still become the order's soup and lacks that ingredient: the team's reward, the waiter's work included.
    Values of the messages for scripted cooks: ``python -m envs.overcooked_scripted``.

    ## Episode Termination
    Truncated after 400 steps (registration's `max_episode_steps`); never terminated.

    ## Info
    `order`, `soups` (served this episode), `right_soups` (of the order), `wrong_soups`, `waiter_plan` (what
    the waiter takes the cook to have said: `top`, `bottom` or `both`).

    ## Arguments
    - `render_mode`: `"rgb_array"` frames as the overcooked package draws the kitchen.
    - `orders=tuple(ORDERS)`: the orders sampled at reset (uniformly); `reset(options={"order": "onion"})`
      fixes one for that episode.
    - `fast_kitchen=True`: step the kitchen with `envs.overcooked_fast.KitchenDynamics`; `False`: with the
      overcooked package's `get_state_transition` (the same states; the env steps 2.7-4.5x slower, docs/bench.md).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    def __init__(self, render_mode: str | None = None, orders=tuple(ORDERS), fast_kitchen: bool = True):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        unknown = set(orders) - set(ORDERS)
        if unknown or not orders:
            raise ValueError(f"orders must be a non-empty subset of {tuple(ORDERS)}, got {orders}")
        self.orders = tuple(orders)
        self.mdp = OvercookedGridworld.from_grid(
            list(LAYOUT),
            params_to_overwrite={
                "start_all_orders": [{"ingredients": list(r)} for r in ORDERS.values()],
                "old_dynamics": True,  # a full pot starts cooking by itself
                "cook_time": COOK_TIME,
                "delivery_reward": SOUP_REWARD,
            },
        )
        self.kitchen = KitchenDynamics(self.mdp) if fast_kitchen else None
        self.pots = sorted(self.mdp.get_pot_locations(), key=lambda p: p[1])  # top, bottom
        self.width, self.height = self.mdp.width, self.mdp.height
        floor = [(x, y) for y, row in enumerate(self.mdp.terrain_mtx) for x, c in enumerate(row) if c == " "]
        self.floor = frozenset(floor)  # for path_to, which plans every step
        self.rooms = ([c for c in floor if c[0] < self.width // 2], [c for c in floor if c[0] > self.width // 2])
        self.action_space = gym.spaces.Discrete(len(ACTIONS))
        self.observation_space = gym.spaces.Box(0.0, 1.0, (29,), np.float32)
        self.waiter = Waiter(self)
        self.state, self.order = None, self.orders[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        order = (options or {}).get("order")
        if order is None:
            order = self.orders[int(self.np_random.integers(len(self.orders)))]
        elif order not in ORDERS:
            raise ValueError(f"unknown order {order!r}; known: {tuple(ORDERS)}")
        self.order, self.t = order, 0
        self.soups = self.right_soups = 0
        self.waiter.plan = "both"  # until the cook says otherwise
        # each cook starts on a random cell of its room, facing north
        cells = [self.rooms[room][int(self.np_random.integers(len(self.rooms[room])))] for room in (0, 1)]
        self.state = OvercookedState.from_player_positions(cells, all_orders=self.mdp.start_all_orders)
        return self._obs(), self._info()

    def step(self, action):
        cook_action = ACTIONS[int(action)]
        if cook_action == Action.INTERACT and self.facing_terrain(0) == "X":
            cook_action = Action.STAY  # no putting down on counters
        waiter_action = self.waiter.act(self.state)
        # the MDP moves the cook first: an ingredient both put into one pot this step is judged after the cook's
        cook_reward, cook_put = self._placement(0, cook_action)
        waiter_reward, _ = self._placement(1, waiter_action, cook_put)
        shaping = cook_reward + waiter_reward
        served = self._served_soup(waiter_action)
        if self.kitchen is not None:
            self.state = self.kitchen.step(self.state, (cook_action, waiter_action))
        else:
            self.state, _ = self.mdp.get_state_transition(self.state, (cook_action, waiter_action))
        right = int(served is not None and Counter(served) == Counter(ORDERS[self.order]))
        self.soups += served is not None
        self.right_soups += right
        self.t += 1
        return self._obs(), SOUP_REWARD * right + shaping, False, False, self._info()

    def tell_waiter(self, intent: str) -> None:
        """What the waiter takes the cook to have said (one of ``COOK_INTENTS``); it keeps to it until told
        otherwise, or until the episode ends."""
        if intent not in COOK_INTENTS:
            raise ValueError(f"the cook can say {COOK_INTENTS}, got {intent!r}")
        self.waiter.plan = intent

    def render(self):
        """The kitchen as the overcooked package draws it (an RGB array), with ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        # no display, no sound card here; "offscreen" as SideMergeEnv.render sets it: SDL's "dummy" would leave the
        # road black in a process that renders both (the kitchen draws the same with either)
        os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
        import pygame
        from overcooked.visualization.state_visualizer import StateVisualizer

        surface = StateVisualizer().render_state(self.state, grid=self.mdp.terrain_mtx)
        return np.ascontiguousarray(pygame.surfarray.array3d(surface).transpose(1, 0, 2))

    def facing_terrain(self, player: int) -> str:
        """The terrain the player faces ('X' counter, 'P' pot, 'O', 'T', 'D', 'S', ' ' floor)."""
        position, facing = self.state.players[player].position, self.state.players[player].orientation
        x, y = position[0] + facing[0], position[1] + facing[1]
        return self.mdp.get_terrain_type_at_pos((x, y))

    def _placement(self, player: int, action, before=None) -> tuple[float, tuple | None]:
        """The shaping reward of ``player``'s ``action`` and, if it puts an ingredient into a pot that can
        take it, (that pot, the ingredient); ``before`` is such a placement by the other player earlier in the
        same step, counted in the pot's contents."""
        cook = self.state.players[player]
        if action != Action.INTERACT or not cook.has_object() or self.facing_terrain(player) != "P":
            return 0.0, None
        ingredient = cook.get_object().name
        if ingredient not in ORDER_INGREDIENTS:
            return 0.0, None
        pot = (cook.position[0] + cook.orientation[0], cook.position[1] + cook.orientation[1])
        inside = self.pot_ingredients(pot) + ((before[1],) if before is not None and before[0] == pot else ())
        soup = self.state.get_object(pot) if self.state.has_object(pot) else None
        if len(inside) >= 3 or (soup is not None and not soup.is_idle):
            return 0.0, None  # the pot takes nothing more
        return (PLACEMENT_REWARD if ingredient in missing_ingredients(inside, self.order) else 0.0), (pot, ingredient)

    def dispensers(self, ingredient: str) -> list:
        """Where ``ingredient`` (onion or tomato) is dispensed, in both rooms."""
        if ingredient == "onion":
            return self.mdp.get_onion_dispenser_locations()
        return self.mdp.get_tomato_dispenser_locations()

    def pot_ingredients(self, pot) -> tuple:
        return tuple(self.state.get_object(pot).ingredients) if self.state.has_object(pot) else ()

    def _served_soup(self, waiter_action):
        """The ingredients of the soup the waiter serves with ``waiter_action``, or None."""
        waiter = self.state.players[1]
        holds_soup = waiter.has_object() and waiter.get_object().name == "soup"
        if waiter_action == Action.INTERACT and holds_soup and self.facing_terrain(1) == "S":
            return tuple(waiter.get_object().ingredients)
        return None

    def _obs(self) -> np.ndarray:
        cook, waiter = self.state.players
        obs = [cook.position[0] / (self.width - 1), cook.position[1] / (self.height - 1)]
        obs += FACING.get(cook.orientation, NOT_FACING)
        obs += HOLDING.get(cook.held_object.name if cook.held_object is not None else None, NOT_HOLDING)
        obs += [waiter.position[0] / (self.width - 1), waiter.position[1] / (self.height - 1)]
        obs += HOLDING.get(waiter.held_object.name if waiter.held_object is not None else None, NOT_HOLDING)
        for pot in self.pots:
            soup = self.state.objects.get(pot)
            if soup is None:
                obs += EMPTY_POT
                continue
            ingredients, tick = soup.ingredients, soup._cooking_tick
            cook_time = soup_cook_time(soup) if tick >= 0 else None  # none before it starts (no recipe yet)
            cooking, ready = tick >= 0 and tick < cook_time, tick >= 0 and tick >= cook_time
            # the cooking time left, clipped to [0, 1] (a soup given a longer cook_time than the pot's)
            left = min(max(0, cook_time - tick) / COOK_TIME, 1.0) if cooking else 0.0
            obs += [ingredients.count("onion") / 3, ingredients.count("tomato") / 3, float(cooking), left, float(ready)]
        obs.append(max(1.0 - self.t / 400, 0.0))  # clipped at 0 past the 400th step (without the TimeLimit)
        return np.array(obs, np.float32)  # every other entry is within [0, 1] by construction

    def _info(self) -> dict:
        return {
            "order": self.order,
            "soups": self.soups,
            "right_soups": self.right_soups,
            "wrong_soups": self.soups - self.right_soups,
            "waiter_plan": self.waiter.plan,
        }


def path_to(env: KitchenOrdersEnv, player: int, target_tiles, blocked=()) -> object:
    """The first action of a shortest path that brings ``player`` next to one of ``target_tiles`` and facing
    it (breadth-first over floor cells; moving against a non-floor tile turns without moving), or INTERACT
    when it already faces one. STAY when none can be reached."""
    player_state = env.state.players[player]
    return first_action(
        env.floor, player_state.position, player_state.orientation, frozenset(target_tiles), frozenset(blocked)
    )


@functools.cache
def first_action(floor: frozenset, start: tuple, facing: tuple, targets: frozenset, blocked: frozenset) -> object:
    """``path_to``'s answer from ``start`` facing ``facing``, remembered: the scripted players ask at every step,
    from the few cells of a small kitchen."""
    if (start[0] + facing[0], start[1] + facing[1]) in targets:
        return Action.INTERACT
    floor = floor - blocked
    first_move, queue = {start: None}, deque([start])  # cell -> the first action of the path to it
    while queue:
        cell = queue.popleft()
        for d in Direction.ALL_DIRECTIONS:
            if (cell[0] + d[0], cell[1] + d[1]) in targets:  # from here: turn to face it, then interact
                return d if cell == start else first_move[cell]
        for d in Direction.ALL_DIRECTIONS:
            nxt = (cell[0] + d[0], cell[1] + d[1])
            if nxt in floor and nxt not in first_move:
                first_move[nxt] = d if cell == start else first_move[cell]
                queue.append(nxt)
    return Action.STAY


COOK_INTENTS = INTENTS["overcooked_cook"]  # what the cook can tell the waiter: the pot(s) the cook fills
WAITER_POT = {"top": 1, "bottom": 0, "both": None}  # the pot (index into env.pots) the waiter then fills


class Waiter:
    """The scripted partner. It plates the first soup that is ready (of the order or not: a pot must be cleared
    to be used again) and serves it. Told by the cook which pot the cook fills (``plan``: ``top`` or
    ``bottom``, ``envs.overcooked_speech``), it also fills the other pot with the order's soup from its own
    dispensers, and never the cook's; with ``both`` (the default, and all a silent cook gets) it never touches
    an ingredient. An ingredient its pot can no longer take (the cook got there first) goes in the bin."""

    def __init__(self, env: KitchenOrdersEnv):
        self.env = env
        self.plan = "both"

    def act(self, state):
        env, waiter = self.env, state.players[1]
        held = waiter.held_object.name if waiter.held_object is not None else None
        cook = [state.players[0].position]
        soups = {p: state.objects[p] for p in env.pots if p in state.objects}
        ready = [p for p, soup in soups.items() if soup_is_ready(soup)]
        if held == "soup":
            return path_to(env, 1, env.mdp.get_serving_locations(), cook)
        own = self._pots()
        if held in ORDER_INGREDIENTS:
            takers = [p for p in own if held in missing_ingredients(env.pot_ingredients(p), env.order)]
            if not takers:
                waiter.remove_object()  # the bin
                return Action.STAY
            return path_to(env, 1, takers[:1], cook)
        if held is None:
            missing = missing_ingredients(env.pot_ingredients(own[0]), env.order) if own and not ready else ()
            if missing:  # fetch what its pot lacks, onions first
                return path_to(env, 1, env.dispensers(missing[0]), cook)
            return path_to(env, 1, env.mdp.get_dish_dispenser_locations(), cook)
        # with a dish: plate a ready soup, else wait facing the pot that will be ready first
        waiting = sorted(soups, key=lambda p: (not soup_is_cooking(soups[p]), -len(soups[p]._ingredients)))
        action = path_to(env, 1, (ready or waiting or env.pots)[:1], cook)
        return action if ready or action != Action.INTERACT else Action.STAY

    def _pots(self) -> list:
        """The pot the waiter fills under its plan (none with ``both``)."""
        pot = WAITER_POT[self.plan]
        return [] if pot is None else [self.env.pots[pot]]
