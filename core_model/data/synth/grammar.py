"""Fetch instructions and scene descriptions from a small grammar.

For each object the planner finds meanings (see `semantics`) that pick it out and nothing
else: attributes alone when they suffice, else attributes plus a location, a relation to an
anchor object or an extreme ("on the far left of the upper right box"). Each meaning is then
said in one of many ways: plain, polite or casual, with or without a destination.

Planted causes, recorded per instruction:
- OOV: a word WordPiece splits ("rectangle", "toothbrush", "pls", a misspelling); the planted
  label is whatever the tokenizer says, so it is true by construction;
- AE: the location phrase fits the target and a look-alike ("the red can in the upper left
  box" with two there);
- ER / IVI: the object itself is planted (see `world`), so all its instructions carry it.
Every word the grammar uses otherwise is a single WordPiece; tests check that.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ...model.tokenizer import InstructionTokenizer
from .catalog import CATALOG
from .semantics import (
    ANCHORED,
    SIDES,
    Meaning,
    attribute_matches,
    needs_context,
    picks_out,
    relation_truth,
    resolve,
)
from .world import SceneObject, SynthScene

P_AE, P_OOV = 0.06, 0.06          # chance per instruction (AE only where a look-alike allows)
P_DEST, P_CASUAL = 0.45, 0.22
INSTRUCTIONS_PER_OBJECT = 3

SIZE_WORDS = {"small": ("small", "little"), "large": ("large", "big")}
COLOUR_WORDS = {"grey": ("grey", "gray")}
PATTERN_ADJ = {"striped": ("striped",), "dotted": ("dotted", "spotted"), "checked": ("checked",)}
PATTERN_POST = {"striped": ("with stripes",), "dotted": ("with dots", "with polka dots"),
                "checked": ("with a checked pattern",)}
GENERIC = ("one", "thing", "item", "object")
BOX_POS = {"tl": ("upper left", "top left"), "tr": ("upper right", "top right"),
           "bl": ("lower left", "bottom left"), "br": ("lower right", "bottom right")}
BIN_NOUNS = ("box", "box", "bin", "container")
SIDE_WORDS = {"left": ("on the left side", "on the left"),
              "right": ("on the right side", "on the right"),
              "top": ("at the top", "in the upper half"),
              "bottom": ("at the bottom", "in the lower half")}
ROOM_PLACES = {"shelf/1": ("bottom shelf", "lowest shelf"),
               "shelf/2": ("middle shelf", "second shelf"),
               "shelf/3": ("top shelf", "highest shelf", "upper shelf"),
               "table": ("table",), "sink": ("sink",), "cabinet": ("cabinet",)}
FURNITURE = {"shelf": ("on the shelf",)}
RELATION_WORDS = {"next_to": ("next to", "beside", "near", "by", "close to"),
                  "left_of": ("to the left of", "left of", "on the left of"),
                  "right_of": ("to the right of", "right of", "on the right of"),
                  "above": ("above", "just above"), "below": ("below", "just below")}
EXTREME_WORDS = {"leftmost": ("on the far left of", "closest to the left edge of"),
                 "rightmost": ("on the far right of", "closest to the right edge of"),
                 "topmost": ("closest to the top of", "at the very top of"),
                 "bottommost": ("closest to the bottom of", "at the very bottom of")}
VERBS = ("pick up", "grab", "take", "get", "fetch", "bring me", "hand me", "give me")
PLAIN = ("{V} the {X}.", "Please {v} the {X}.", "Could you {v} the {X}?", "I want the {X}.",
         "The {X}, please.")
PLAIN_DEST = ("Move the {X} to {D}.", "Put the {X} {into} {D}.",
              "{V} the {X} and put it {in} {D}.", "Please move the {X} {into} {D}.",
              "{V} the {X}, then put it {in} {D}.")
CASUAL = ("{hey}grab that {X}", "{hey}can u get the {X}", "i need the {X}", "the {X} please",
          "get me the {X} thanks", "{hey}just grab the {X}")
CASUAL_DEST = ("stick the {X} {into} {D}", "move that {X} over to {D}",
               "toss the {X} {into} {D}", "{hey}put the {X} {into} {D} thanks")
HEY = ("", "hey ", "ok ", "yo ")
# Planted OOV: words this vocabulary splits into pieces
OOV_NOUNS = {"bottle": "flask", "tube": "toothpaste", "brush": "toothbrush", "bag": "baggie",
             "doll": "plushie", "cup": "teacup", "cloth": "washcloth", "box": "carton",
             "pen": "biro", "car": "minicar", "ball": "beachball", "sponge": "scrubber",
             "package": "blister pack", "tape": "masking tape"}
OOV_SHAPES = {**{k: ("rectangle", "cuboid", "oblong", "squarish") for k in
                 ("box", "book", "package", "sponge", "cloth", "bag")},
              **{k: ("roundish", "roundy") for k in ("ball", "apple", "tape", "jar", "cup")},
              **{k: ("longish", "cylindric") for k in
                 ("can", "bottle", "pen", "battery", "tube", "brush", "banana")},
              "doll": ("pillowy",), "car": ("boxy",)}
OOV_GENERIC = ("thingy", "doohickey", "thingamajig")
OOV_PATTERNS = {"striped": "stripy", "dotted": "spotty", "checked": "checkered"}
OOV_CASUAL = ("pls grab the {X}", "gimme the {X}", "lemme have the {X}")
OOV_CASUAL_DEST = ("pls move the {X} to {D}", "pls put the {X} {into} {D}")
MENTION_SETS = (("colour", "kind"), ("kind",), ("colour", "pattern", "kind"),
                ("size", "colour", "kind"), ("pattern", "kind"), ("size", "kind"),
                ("size", "colour", "pattern", "kind"), ("colour",))


def swap_place(instruction: str, info: dict, rng: np.random.Generator
               ) -> tuple[str, str] | None:
    """The instruction with the box it names for the target ("in the upper left box") changed to
    another box, and that box; None where it names none or the phrase is not found (misspelled).
    The target's own phrase comes before any destination in every frame, so the first match is
    it."""
    where = info.get("location") or {}
    if where.get("type") != "place" or where.get("value") not in BOX_POS:
        return None
    found = [(m.start(), m.end()) for phrase in BOX_POS[where["value"]]
             for m in [re.search(rf"\b{phrase}\b", instruction, re.IGNORECASE)] if m]
    if not found:
        return None
    start, end = min(found)
    other = str(rng.choice(sorted(set(BOX_POS) - {where["value"]})))
    return instruction[:start] + str(rng.choice(BOX_POS[other])) + instruction[end:], other


@dataclass
class Instruction:
    text: str
    meaning: Meaning
    kinds: list[str]
    needs_context: bool
    planted: str | None
    misspelled: bool
    destination: str | None
    anchor_mentions: list[dict[str, str]]

    def info(self) -> dict:
        rel = self.meaning.relation
        loc = self.meaning.location
        return {"kinds": self.kinds, "needs_context": self.needs_context,
                "planted": self.planted, "misspelled": self.misspelled,
                "mentions": self.meaning.mention_dict,
                "location": None if loc is None else {"type": loc[0], "value": loc[1]},
                "relation": None if rel is None else {"type": rel[0], "anchors": list(rel[1]),
                                                      "anchor_mentions": self.anchor_mentions},
                "destination": self.destination}


def _choice(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _article(phrase: str) -> str:
    return ("an " if phrase[:1] in "aeiou" else "a ") + phrase


def plural(noun: str) -> str:
    if noun.endswith(("s", "x", "sh", "ch")):
        return noun + "es"
    if noun.endswith("y") and noun[-2:-1] not in "aeiou":
        return noun[:-1] + "ies"
    return noun + "s"


def mention_options(obj: SceneObject) -> list[dict[str, str]]:
    """Ways to name the object by its attributes, plain ones first. A plain pattern or a
    medium size is never said."""
    attrs = obj.attributes()
    out = []
    for keys in MENTION_SETS:
        if ("pattern" in keys and attrs["pattern"] == "plain") or (
                "size" in keys and attrs["size"] == "medium"):
            continue
        out.append({k: attrs[k] for k in keys})
    return out


def full_mentions(obj: SceneObject) -> dict[str, str]:
    """Every attribute worth saying: kind and colour, and pattern and size unless plain."""
    m = {"colour": obj.colour, "kind": obj.kind}
    if obj.pattern != "plain":
        m["pattern"] = obj.pattern
    if obj.size != "medium":
        m["size"] = obj.size
    return m


def _look(obj: SceneObject) -> tuple:
    """What an object looks like, as far as words go: look-alikes share it."""
    return tuple(sorted(full_mentions(obj).items()))


class Grammar:
    def __init__(self, tokenizer: InstructionTokenizer):
        self.tok = tokenizer
        self._oov_cache: dict[str, bool] = {}

    # --- the tokenizer's view -----------------------------------------------------------------
    def oov_words(self, text: str) -> list[str]:
        return [w.text for w in self.tok.tokenize(text).oov_words]

    def _word_oov(self, word: str) -> bool:
        if word not in self._oov_cache:
            self._oov_cache[word] = bool(self.tok.tokenize(word).oov_words)
        return self._oov_cache[word]

    # --- planning ----------------------------------------------------------------------------
    def anchor_names(self, scene: SynthScene) -> list[dict[str, str] | None]:
        """For each object, the plainest attribute-only name that fits it alone (or None)."""
        out = []
        for i, obj in enumerate(scene.objects):
            out.append(next((m for m in mention_options(obj) if "kind" in m
                             and attribute_matches(scene, m) == [i]), None))
        return out

    def meanings(self, scene: SynthScene, i: int, anchors: list[dict | None]) -> dict[str, list]:
        """Meanings that pick out object i, grouped by strategy."""
        obj = scene.objects[i]
        place = ("place", obj.place)
        groups: dict[str, list[Meaning]] = {"attribute": [], "location": [], "relation": [],
                                            "extreme": []}
        near = [j for j, o in enumerate(scene.objects) if j != i and o.place == obj.place
                and anchors[j] is not None]
        rels = [(kind, (j,)) for j in near for kind in RELATION_WORDS
                if (scene.domain == "tabletop" or kind not in ("above", "below"))
                and relation_truth(scene, i, (kind, (j,))) is True]
        rels += [("between", (a, b)) for a in near for b in near if a < b
                 and relation_truth(scene, i, ("between", (a, b))) is True]
        extremes = ("leftmost", "rightmost") + (("topmost", "bottommost")
                                                if scene.domain == "tabletop" else ())
        if scene.domain == "tabletop":
            coarse = [("side", s) for s, boxes in SIDES.items() if obj.place in boxes]
        else:
            coarse = [("furniture", "shelf")] if obj.place.startswith("shelf") else []
        for m in mention_options(obj)[:5]:
            same = attribute_matches(scene, m)
            if same == [i]:
                groups["attribute"].append(Meaning.of(m))
            for loc in coarse:
                if len(same) > 1 and picks_out(scene, Meaning.of(m, loc), i, same):
                    groups["location"].append(Meaning.of(m, loc))
            mm = Meaning.of(m, place)
            if picks_out(scene, mm, i, same):
                groups["location"].append(mm)
            elif len(resolve(scene, mm, same)) > 1:
                for ext in extremes:
                    me = Meaning.of(m, place, (ext, ()))
                    if picks_out(scene, me, i, same):
                        groups["extreme"].append(me)
            for rel in rels if len(groups["relation"]) < 12 else ():
                for loc in (None, place):
                    mm = Meaning.of(m, loc, rel)
                    if picks_out(scene, mm, i, same):
                        groups["relation"].append(mm)
        return groups

    def ambiguous(self, scene: SynthScene, i: int) -> Meaning | None:
        """A meaning whose location phrase fits the target and a look-alike (planted AE)."""
        obj = scene.objects[i]
        m = full_mentions(obj)
        locs = [("place", obj.place)]
        if scene.domain == "tabletop":
            locs += [("side", s) for s, boxes in SIDES.items() if obj.place in boxes]
        elif obj.place.startswith("shelf"):
            locs.append(("furniture", "shelf"))
        for loc in locs:
            mm = Meaning.of(m, loc)
            found = resolve(scene, mm)
            if i in found and len(found) > 1:
                return mm
        return None

    def instructions(self, scene: SynthScene, i: int, rng: np.random.Generator,
                     anchors: list[dict | None]) -> list[Instruction]:
        groups = self.meanings(scene, i, anchors)
        weights = {"attribute": 1.0, "location": 2.0, "relation": 2.5, "extreme": 1.2}
        live = [g for g in groups if groups[g]]
        obj = scene.objects[i]
        if not live:                 # rare: e.g. the middle one of three look-alikes in a row
            groups["ambiguous"] = [Meaning.of(full_mentions(obj), ("place", obj.place))]
            live = ["ambiguous"]
            weights["ambiguous"] = 1.0
        order: list[str] = []
        while len(order) < INSTRUCTIONS_PER_OBJECT:
            pool = [g for g in live if g not in order] or live
            p = np.array([weights[g] for g in pool])
            order.append(pool[int(rng.choice(len(pool), p=p / p.sum()))])
        out: list[Instruction] = []
        used: set[str] = set()
        for group in order:
            options = groups[group]
            between = [m for m in options if m.relation and m.relation[0] == "between"]
            meaning = _choice(rng, between if between and rng.random() < 0.5 else options)
            planted: str | None = "AE" if group == "ambiguous" else obj.planted
            oov = False
            if planted is None:
                r = rng.random()
                ae = self.ambiguous(scene, i) if r < P_AE else None
                if ae is not None:
                    meaning, planted = ae, "AE"
                elif r >= 1 - P_OOV:
                    oov = True
            for _ in range(8):
                inst = self.say(scene, i, meaning, rng, planted, oov, anchors)
                if inst.text not in used:
                    break
            used.add(inst.text)
            out.append(inst)
        return out

    # --- saying it ---------------------------------------------------------------------------
    def noun_phrase(self, rng: np.random.Generator, mentions: dict[str, str],
                    oov: str | None = None, plural_ok: bool = False) -> str:
        """"red striped bottle", "red bottle with stripes", ...; with `plural_ok` the noun
        comes last, so a plural can be made by changing it."""
        words: list[str] = []
        post = ""
        if "size" in mentions:
            words.append(_choice(rng, SIZE_WORDS[mentions["size"]]))
        if "colour" in mentions:
            words.append(_choice(rng, COLOUR_WORDS.get(mentions["colour"],
                                                       (mentions["colour"],))))
        if "pattern" in mentions:
            pattern = mentions["pattern"]
            if oov == "pattern":
                words.append(OOV_PATTERNS[pattern])
            elif plural_ok or rng.random() < 0.65:
                words.append(_choice(rng, PATTERN_ADJ[pattern]))
            else:
                post = " " + _choice(rng, PATTERN_POST[pattern])
        kind = mentions.get("kind")
        if oov == "shape":
            words.append(_choice(rng, OOV_SHAPES[kind]))
        if kind is None:
            noun = _choice(rng, OOV_GENERIC) if oov == "generic" else _choice(rng, GENERIC)
        elif oov == "noun":
            noun = OOV_NOUNS[kind]
        else:
            noun = _choice(rng, CATALOG[kind].nouns)
        return " ".join(words + [noun]) + post

    def place_np(self, rng: np.random.Generator, scene: SynthScene, place: str) -> str:
        if scene.domain == "tabletop":
            return f"the {_choice(rng, BOX_POS[place])} {_choice(rng, BIN_NOUNS)}"
        return f"the {_choice(rng, ROOM_PLACES[place])}"

    @staticmethod
    def _prep(scene: SynthScene, place: str, into: bool = False) -> str:
        inside = scene.domain == "tabletop" or place == "sink"
        return ("into" if into else "in") if inside else ("onto" if into else "on")

    def location_phrase(self, rng, scene: SynthScene, loc: tuple[str, str]) -> str:
        kind, value = loc
        if kind == "place":
            return f"{self._prep(scene, value)} {self.place_np(rng, scene, value)}"
        if kind == "side":
            return _choice(rng, SIDE_WORDS[value])
        return _choice(rng, FURNITURE[value])

    def say(self, scene: SynthScene, i: int, meaning: Meaning, rng: np.random.Generator,
            planted: str | None, oov: bool, anchors: list[dict | None]) -> Instruction:
        obj = scene.objects[i]
        mentions = meaning.mention_dict
        kind = mentions.get("kind")
        oov_mode = None
        if oov:
            modes = ["misspell", "casual"]
            modes += ["generic"] if kind is None else ["shape"]
            modes += ["noun"] if kind in OOV_NOUNS else []
            modes += ["pattern"] if "pattern" in mentions else []
            oov_mode = _choice(rng, modes)
        target = self.noun_phrase(rng, mentions, oov_mode)
        mods: list[str] = []
        anchor_mentions: list[dict[str, str]] = []
        rel = meaning.relation
        if rel is not None and rel[0] not in ANCHORED:
            mods.append(f"{_choice(rng, EXTREME_WORDS[rel[0]])} "
                        f"{self.place_np(rng, scene, meaning.location[1])}")
        else:
            if meaning.location is not None:
                mods.append(self.location_phrase(rng, scene, meaning.location))
            if rel is not None:
                anchor_mentions = [anchors[a] for a in rel[1]]
                names = [f"the {self.noun_phrase(rng, m)}" for m in anchor_mentions]
                phrase = (f"between {names[0]} and {names[1]}" if rel[0] == "between"
                          else f"{_choice(rng, RELATION_WORDS[rel[0]])} {names[0]}")
                mods.insert(int(rng.integers(len(mods) + 1)), phrase)
        x = " ".join([target] + mods)
        dest = obj.dest if rng.random() < P_DEST else None
        casual = oov_mode == "casual" or rng.random() < P_CASUAL
        if oov_mode == "casual":
            frames = OOV_CASUAL_DEST if dest else OOV_CASUAL
        elif casual:
            frames = CASUAL_DEST if dest else CASUAL
        else:
            frames = PLAIN_DEST if dest else PLAIN
        frame = _choice(rng, frames)
        verb = _choice(rng, VERBS)
        text = frame.format(
            X=x, V=verb.capitalize(), v=verb, hey=_choice(rng, HEY),
            D=self.place_np(rng, scene, dest) if dest else "",
            **({"in": self._prep(scene, dest), "into": self._prep(scene, dest, True)}
               if dest else {}))
        if not casual:
            text = text[0].upper() + text[1:]
        misspelled = False
        if oov_mode == "misspell":
            text, misspelled = self._misspell(rng, text)
        if planted is None and self.oov_words(text):
            planted = "OOV"
        kinds = ["attribute"]
        kinds += ["location"] if meaning.location is not None else []
        kinds += ["relation"] if rel is not None else []
        kinds += ["destination"] if dest else []
        kinds += ["casual"] if casual else []
        return Instruction(text, meaning, kinds, needs_context(scene, meaning), planted,
                           misspelled, dest, anchor_mentions)

    def _misspell(self, rng: np.random.Generator, text: str) -> tuple[str, bool]:
        """One content word with a typo the vocabulary does not know; (text, done)."""
        words = text.split(" ")
        spots = [k for k, w in enumerate(words) if w.isalpha() and len(w) >= 4]
        for k in rng.permutation(spots):
            w = words[k]
            for _ in range(4):
                j = int(rng.integers(1, len(w) - 1))
                op = int(rng.integers(4))
                if op == 0:
                    typo = w[:j] + w[j + 1] + w[j] + w[j + 2:]
                elif op == 1:
                    typo = w[:j] + w[j + 1:]
                elif op == 2:
                    typo = w[:j] + w[j] + w[j:]
                else:
                    typo = w[:j] + _choice(rng, "aeiou") + w[j + 1:]
                if typo != w and self._word_oov(typo):
                    words[k] = typo
                    return " ".join(words), True
        return text, False

    # --- scene descriptions --------------------------------------------------------------------
    def describe(self, rng: np.random.Generator, obj: SceneObject, count: int = 1) -> str:
        """"a big red can", or with `count` 2, "two big red cans"."""
        phrase = self.noun_phrase(rng, full_mentions(obj), plural_ok=count > 1)
        if count == 1:
            return _article(phrase)
        words = phrase.split(" ")
        number = {2: "two", 3: "three"}.get(count, str(count))
        return " ".join([number] + words[:-1] + [plural(words[-1])])

    def descriptions(self, scene: SynthScene, rng: np.random.Generator) -> list[str]:
        """2-3 true sentences about several objects and where they are (pretraining text)."""
        out: list[str] = []
        by_place = {p: [i for i, o in enumerate(scene.objects) if o.place == p]
                    for p in scene.places}
        looks: dict[tuple, list[int]] = {}
        for i, obj in enumerate(scene.objects):
            looks.setdefault(_look(obj), []).append(i)
        full = [p for p in scene.places if by_place[p]]
        for p in rng.permutation(full)[:2]:
            here: dict[tuple, list[int]] = {}
            for i in by_place[p]:
                here.setdefault(_look(scene.objects[i]), []).append(i)
            names = [self.describe(rng, scene.objects[ids[0]], len(ids))
                     for ids in list(here.values())[:4]]
            listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
            more = ", among other things" if len(here) > 4 else ""
            where = self.place_np(rng, scene, p)
            verb = "holds" if scene.domain == "tabletop" or p != "table" else "has"
            out.append(f"{where[0].upper()}{where[1:]} {verb} {listed}{more}.")
        for _ in range(12):                    # one true relation, found by a few random tries
            i, j = (int(v) for v in rng.integers(len(scene.objects), size=2))
            kind = _choice(rng, ("next_to", "left_of"))
            if i != j and relation_truth(scene, i, (kind, (j,))) is True:
                words = "next to" if kind == "next_to" else "to the left of"
                place = scene.objects[i].place
                out.append(f"{self.describe(rng, scene.objects[i]).capitalize()} is {words} "
                           f"{self.describe(rng, scene.objects[j])} "
                           f"{self._prep(scene, place)} {self.place_np(rng, scene, place)}.")
                break
        twins = [g for g in looks.values() if len(g) > 1]
        if twins and len(out) < 3:                   # look-alikes, and where they are
            group = twins[int(rng.integers(len(twins)))]
            places = list(dict.fromkeys(scene.objects[i].place for i in group))
            where = " and ".join(f"{self._prep(scene, p)} {self.place_np(rng, scene, p)}"
                                 for p in places)
            out.append(f"There are {self.describe(rng, scene.objects[group[0]], len(group))}"
                       f"{',' if len(places) > 1 else ''} {where}.")
        empty = [p for p in scene.places if not by_place[p]]
        if empty and len(out) < 3:
            where = self.place_np(rng, scene, str(_choice(rng, empty)))
            out.append(f"{where[0].upper()}{where[1:]} is empty.")
        return out[:3]
