"""A faster equivalent of the overcooked package's state transition, for the kitchen of ``KitchenOrders-v0``.

``OvercookedGridworld.get_state_transition`` serves any layout, any number of players and both cooking rules,
and logs a dozen event types for reward shaping. At every step it deep-copies the state through the
constructors, whose order lists are rebuilt and sorted (each ``Recipe`` comparison counts its ingredients
twice: ``Recipe.__int__``), validates the whole state, looks up pot states and judges every potting by a
search over recipes, for events and rewards ``envs/overcooked.py`` never reads (it computes its own): 149 us
a step here, against 22 us for ``KitchenDynamics.step``, which does what the transition does to the state and
nothing else: copy it (into the package's own ``PlayerState``, ``ObjectState``, ``SoupState`` and
``OvercookedState``, so everything that reads ``env.state`` reads it as before), resolve the interactions
(player 0 first), the moves and their collisions, then the cooking (``old_dynamics``: a full pot starts
by itself).

It is equal to the package's, state for state: the same positions, orientations, held objects, pots and
counters (in the same dict order), cooking ticks, orders and timestep. What it leaves out is what does not
touch the state: the event log and the rewards it returns (the env ignores them), and the check that the state
is valid (an illegal action is still refused). ``KitchenOrdersEnv(fast_kitchen=False)`` steps
with the package's own transition; ``tests/test_overcooked.py`` runs whole episodes both ways and compares
them at every step.
"""

from __future__ import annotations

from overcooked.mdp.actions import Action
from overcooked.mdp.overcooked_mdp import ObjectState, OvercookedGridworld, OvercookedState, PlayerState, Recipe, SoupState

DISPENSERS = {"O": "onion", "T": "tomato", "D": "dish"}  # terrain -> what its dispenser hands out
LEGAL_ACTIONS = frozenset(Action.ALL_ACTIONS)


def soup_cook_time(soup: SoupState) -> int:
    """``soup.cook_time`` of a soup that has started cooking, without building its ``Recipe`` (``Recipe.time``
    is the configured ``cook_time`` whenever one is set, as ``KitchenOrdersEnv`` sets it)."""
    if soup._cook_time is not None:
        return soup._cook_time
    return Recipe._cook_time or soup.recipe.time


def soup_is_ready(soup: SoupState) -> bool:
    """``soup.is_ready``."""
    return soup._cooking_tick >= 0 and soup._cooking_tick >= soup_cook_time(soup)


def soup_is_cooking(soup: SoupState) -> bool:
    """``soup.is_cooking``: started, not ready yet."""
    return soup._cooking_tick >= 0 and soup._cooking_tick < soup_cook_time(soup)


class KitchenDynamics:
    """``mdp.get_state_transition(state, joint_action)[0]`` for a two-player ``OvercookedGridworld`` with
    ``old_dynamics`` (the kitchen of ``envs/overcooked.py``); the constructor refuses any other."""

    def __init__(self, mdp: OvercookedGridworld):
        if mdp.num_players != 2 or not mdp.old_dynamics:
            raise ValueError("KitchenDynamics steps two-player kitchens with old_dynamics (a full pot cooks by itself)")
        self.terrain = {(x, y): c for y, row in enumerate(mdp.terrain_mtx) for x, c in enumerate(row)}
        if not set(self.terrain.values()) <= set(" XOTDSP"):
            raise ValueError(f"unknown terrain in {mdp.terrain_mtx}")
        self.floor = frozenset(mdp.get_valid_player_positions())
        self._sorted_orders = {}  # the ids of a state's order list -> (that list, sorted): Recipes are interned

    def step(self, state: OvercookedState, joint_action) -> OvercookedState:
        for action in joint_action:
            if action not in LEGAL_ACTIONS:
                raise ValueError(f"Illegal action {action} in state {state}")
        players = [player.deepcopy() for player in state.players]
        objects = {position: obj.deepcopy() for position, obj in state.objects.items()}
        for player, action in zip(players, joint_action):
            if action == Action.INTERACT:
                self._interact(player, objects)
        self._move(players, joint_action)
        for obj in objects.values():  # step_environment_effects
            if obj.name == "soup":
                if obj._cooking_tick < 0 and len(obj._ingredients) == 3:  # neither cooking nor ready, and full
                    obj._cooking_tick = 0  # begin_cooking
                if soup_is_cooking(obj):
                    obj._cooking_tick += 1
        new_state = OvercookedState.__new__(OvercookedState)  # OvercookedState() would sort the orders again
        new_state.players = tuple(players)
        new_state.objects = objects
        new_state._bonus_orders = self._sorted(state._bonus_orders)
        new_state._all_orders = self._sorted(state._all_orders) if state._all_orders else sorted(Recipe.ALL_RECIPES())
        new_state.timestep = state.timestep + 1
        return new_state

    def _sorted(self, recipes: list) -> list:
        """``sorted(recipes)``, remembered: the same few order lists are sorted at every step."""
        key = tuple(map(id, recipes))
        if key not in self._sorted_orders:
            self._sorted_orders[key] = (list(recipes), sorted(recipes))  # the list keeps its recipes' ids taken
        return list(self._sorted_orders[key][1])

    def _interact(self, player: PlayerState, objects: dict) -> None:
        """``resolve_interacts`` for one player: pick up or put down on a counter, take from a dispenser, plate a
        ready soup with a dish, put an ingredient into a pot that is not full, serve a soup."""
        target = (player.position[0] + player.orientation[0], player.position[1] + player.orientation[1])
        terrain, held = self.terrain[target], player.held_object
        if terrain == "X":
            if held is not None and target not in objects:
                objects[target] = player.remove_object()
                held.position = target
            elif held is None and target in objects:
                player.set_object(objects.pop(target))
        elif held is None:
            if terrain in DISPENSERS:
                player.set_object(ObjectState(DISPENSERS[terrain], player.position))
        elif terrain == "P":
            soup = objects.get(target)
            if held.name == "dish":
                if soup is not None and soup_is_ready(soup):
                    player.remove_object()
                    player.set_object(objects.pop(target))
            elif held.name in Recipe.ALL_INGREDIENTS:
                if soup is None:
                    soup = objects[target] = SoupState(target, ingredients=[])
                if soup._cooking_tick < 0 and len(soup._ingredients) != Recipe.MAX_NUM_INGREDIENTS:  # not soup.is_full
                    soup.add_ingredient(player.remove_object())
        elif terrain == "S" and held.name == "soup":
            player.remove_object()  # served

    def _move(self, players: list, joint_action) -> None:
        """``resolve_movement``: a move onto a non-floor cell only turns the player; players that would end on
        one cell or swap cells both stay where they were (turned)."""
        old = [player.position for player in players]
        new, orientations = [], []
        for player, action in zip(players, joint_action):
            position, orientation = player.position, player.orientation
            if action != Action.INTERACT and action != Action.STAY:
                orientation = action
                moved = (position[0] + action[0], position[1] + action[1])
                position = moved if moved in self.floor else position
            new.append(position)
            orientations.append(orientation)
        if new[0] == new[1] or (new[0] == old[1] and new[1] == old[0]):
            new = old
        for player, position, orientation in zip(players, new, orientations):
            player.update_pos_and_or(position, orientation)
