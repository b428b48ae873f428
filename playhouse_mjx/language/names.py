"""Words for the things in the house, read from `playhouse_mjx.catalogue` when it is importable.

The setter and the judge index these lists with the integer ids stored in the state
(`Objects.category`, `Objects.colour`, `House.furn_kind`, `House.room_type`), so they must be the
catalogue's own lists in the catalogue's order. The fallbacks below only let the language module
import (and its tests run) before/without the catalogue.
"""
from __future__ import annotations

_FALLBACK_OBJECTS = ('duck', 'ball', 'book', 'cup', 'plate', 'teddy bear', 'helicopter',
                     'aeroplane', 'car', 'train', 'robot', 'banana', 'apple', 'carrot', 'clock',
                     'lamp', 'bottle', 'block', 'hat', 'boat', 'rocket', 'dinosaur', 'giraffe',
                     'chair toy', 'drum')
_FALLBACK_COLOURS = ('red', 'green', 'blue', 'yellow', 'orange', 'purple', 'pink', 'white', 'black',
                     'brown', 'grey', 'cyan')
_FALLBACK_FURNITURE = ('table', 'bookshelf', 'bed', 'sofa', 'chair', 'stool', 'cabinet', 'counter',
                       'bathtub', 'box', 'basket', 'shelf')
_FALLBACK_ROOMS = ('living room', 'bedroom', 'kitchen', 'bathroom')


def _load():
  try:
    from playhouse_mjx import catalogue  # pylint: disable=g-import-not-at-top
    return (tuple(catalogue.OBJECT_NAMES), tuple(catalogue.COLOUR_NAMES),
            tuple(catalogue.FURNITURE_NAMES), tuple(catalogue.ROOM_NAMES), True)
  except Exception:  # pylint: disable=broad-except  (catalogue missing or half-written)
    return (_FALLBACK_OBJECTS, _FALLBACK_COLOURS, _FALLBACK_FURNITURE, _FALLBACK_ROOMS, False)


OBJECT_NAMES, COLOUR_NAMES, FURNITURE_NAMES, ROOM_NAMES, FROM_CATALOGUE = _load()
# How rooms are said (the catalogue's ids are single words, e.g. 'living').
ROOM_WORDS = tuple({'living': 'living room'}.get(n, n) for n in ROOM_NAMES)
DRUM = OBJECT_NAMES.index('drum') if 'drum' in OBJECT_NAMES else -1
NUMBER_WORDS = ('zero', 'one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight', 'nine',
                'ten', 'eleven', 'twelve', 'thirteen', 'fourteen', 'fifteen', 'sixteen',
                'seventeen', 'eighteen', 'nineteen', 'twenty')
MAX_COUNT = len(NUMBER_WORDS) - 1

# Extra accepted words for colours (judge normalisation); keys are catalogue colour names. Only
# single words that name no other colour (so "light blue" for cyan is not here: it says "blue").
COLOUR_SYNONYMS = {
    'grey': ('gray',),
    'gray': ('grey',),
    'purple': ('violet', 'lilac'),
    'cyan': ('turquoise', 'aqua'),
    'pink': ('magenta',),
    'brown': ('tan',),
    'red': ('crimson',),
    'orange': ('amber',),
    'white': ('ivory',),
    'yellow': ('golden',),
    'green': ('lime',),
    'blue': ('navy',),
}
# Containers: furniture kinds objects go *in* (also found from House.surf_container at run time).
CONTAINER_WORDS = ('box', 'basket', 'bathtub', 'bin', 'crate', 'drawer', 'chest')
