"""The caption lexicon: the English the captioner (``captions``) writes with, as data.

Placeholders: {p} possessive (his / her / their / its / your / the), {self} reflexive, {side} / {other}
the side a fact is about and the opposite one, {lead} / {trail} the foot ahead / behind. "v": verb
phrases in the base form (conjugated by ``v3`` / ``ving``), "w": absolute phrases that follow "with"
("with both arms raised"), "n": noun phrases.

The kit is judged on free-form text no template produces, so the point is breadth of language, not a
fixed wording; the frozen text tower of the teacher carries the rest.
"""
from __future__ import annotations

import re

from .errors import OohmgError

# Phrasings of every concept (``posecodes.CONCEPTS``; a left / right pair shares one entry, see ``SIDED``)
# and of the salient postures.
LEX = {
    "arms up": dict(
        v=["raise both arms", "raise {p} arms above {p} head", "lift both hands overhead", "put {p} hands up",
           "reach up with both arms", "hold both arms up high", "stretch {p} arms toward the sky",
           "throw {p} hands up in the air", "reach for the ceiling", "lift {p} arms straight up",
           "put both hands in the air", "stretch upward with both hands", "hold {p} hands high above {p} head",
           "raise {p} hands overhead", "reach skyward", "put {p} arms up"],
        w=["both arms raised", "{p} arms up", "{p} hands above {p} head", "both hands up in the air",
           "arms stretched overhead", "{p} arms raised high", "hands held high", "both arms pointing up",
           "arms reaching toward the sky", "{p} hands up high", "arms lifted above the head",
           "both hands over {p} head"],
        n=["a pose with both arms raised", "an overhead reach", "a hands-up pose", "an arms-up stretch",
           "a double arm raise", "a reach for the sky", "an overhead stretch"]),
    "side arm up": dict(
        v=["raise {p} {side} arm", "lift {p} {side} hand above {p} head", "put {p} {side} hand up",
           "reach up with {p} {side} hand", "hold {p} {side} arm up high", "stretch {p} {side} arm toward the sky",
           "raise one arm, the {side} one", "put {p} {side} hand in the air", "reach overhead with the {side} arm",
           "raise {p} {side} hand while the {other} arm stays down", "wave {p} {side} hand above {p} head",
           "lift {p} {side} arm straight up", "point up with {p} {side} hand"],
        w=["{p} {side} arm raised", "the {side} hand above {p} head", "one arm up, the {side} one",
           "the {side} arm up and the {other} arm down", "{p} {side} hand held high",
           "{p} {side} arm stretched overhead", "the {side} hand up in the air", "only the {side} arm raised",
           "{p} {side} arm up and {p} {other} arm by {p} side"],
        n=["a one-armed reach with the {side} hand", "a {side} arm raise", "a {side}-handed reach upward",
           "a raised {side} hand", "a single-arm raise on the {side}"]),
    "arms out": dict(
        v=["stretch {p} arms out to the sides", "hold both arms out sideways", "spread {p} arms wide",
           "extend both arms to the sides", "make a T with {p} arms", "hold {p} arms out horizontally",
           "open {p} arms wide", "reach out to both sides", "stand in a T-pose",
           "hold {p} arms level with {p} shoulders, out to the sides", "spread both arms like wings",
           "balance with {p} arms outstretched"],
        w=["arms out to the sides", "both arms extended sideways", "{p} arms spread wide",
           "arms held horizontally", "arms straight out at shoulder height", "{p} arms outstretched",
           "arms stretched out like wings", "arms forming a T", "both arms out level with the shoulders",
           "{p} arms wide open"],
        n=["a T-pose", "a T shape", "a pose with outstretched arms", "an arms-wide stance",
           "a wide-armed pose", "an airplane pose"]),
    "arms forward": dict(
        v=["stretch both arms out in front", "hold {p} arms straight forward", "reach forward with both hands",
           "extend {p} arms in front of {p} body", "point both arms ahead",
           "hold both hands out in front at shoulder height", "reach out in front with both arms",
           "push both arms forward", "hold {p} arms out like a sleepwalker", "stretch {p} hands forward",
           "reach straight ahead"],
        w=["both arms extended forward", "arms straight out in front", "{p} hands reaching forward",
           "arms held out in front at shoulder height", "{p} arms stretched ahead", "both arms pointing forward",
           "arms parallel to the ground in front", "{p} arms out in front of {p} chest"],
        n=["a forward reach with both arms", "a zombie pose", "an arms-forward pose",
           "a two-handed forward reach", "a sleepwalker pose"]),
    "hands on hips": dict(
        v=["put {p} hands on {p} hips", "rest both hands on {p} hips", "place {p} hands on {p} waist",
           "stand with hands on hips", "plant {p} fists on {p} hips",
           "hold {p} hands at {p} waist with the elbows out", "put {p} hands on {p} sides, elbows out",
           "stand akimbo", "rest {p} fists at {p} waist"],
        w=["hands on {p} hips", "both hands resting on the hips", "{p} hands on {p} waist", "arms akimbo",
           "fists on the hips", "hands at the waist and elbows pointing out", "elbows out and hands on the hips"],
        n=["a hands-on-hips pose", "an akimbo stance", "a superhero pose",
           "a confident stance with hands on the hips", "a power pose"]),
    "hands on head": dict(
        v=["put {p} hands on {p} head", "place both hands on top of {p} head", "hold {p} head with both hands",
           "rest {p} hands on {p} head", "clasp {p} hands behind {p} head", "touch {p} head with both hands",
           "put both hands to {p} head", "cover {p} head with {p} hands", "grab {p} head"],
        w=["both hands on {p} head", "hands resting on the head", "{p} hands on top of {p} head",
           "hands behind the head", "both hands touching the head", "hands clasped on the head",
           "elbows up and hands on {p} head"],
        n=["a hands-on-head pose", "a surrender pose with hands on the head", "a head-holding pose"]),
    "arms crossed": dict(
        v=["cross {p} arms", "fold {p} arms across {p} chest", "cross {p} arms in front of {p} chest",
           "stand with folded arms", "hold {p} arms crossed", "fold both arms",
           "cross {p} forearms over {p} chest", "wrap {p} arms across {p} body"],
        w=["arms crossed", "{p} arms folded across {p} chest", "arms crossed over the chest",
           "forearms folded in front of the body", "{p} arms folded", "hands tucked under the opposite arms",
           "arms crossed in front"],
        n=["a crossed-arms pose", "a folded-arms stance", "a defensive stance with arms crossed",
           "an arms-folded posture"]),
    "squat": dict(
        v=["squat", "squat down", "crouch down", "do a deep squat", "sink into a squat", "crouch low",
           "squat on {p} heels", "drop into a low squat", "hunker down",
           "bend both knees deeply & lower {p} hips", "get down in a squat", "lower {p} hips toward the ground",
           "squat all the way down", "crouch"],
        w=["knees deeply bent and hips low", "hips dropped low", "both knees fully bent", "{p} hips near {p} heels",
           "the body crouched low", "{p} bottom close to the ground"],
        n=["a deep squat", "a squat", "a low crouch", "a squatting pose", "a full squat", "a crouching position",
           "a crouch"]),
    "kneel": dict(
        v=["kneel", "kneel down", "kneel on the floor", "get down on {p} knees", "drop to {p} knees",
           "go down on {p} knees", "kneel on the ground", "rest on {p} knees", "kneel upright",
           "go down on one knee"],
        w=["a knee on the ground", "{p} knees on the floor", "shins flat on the ground", "the knees down",
           "{p} weight on {p} knees"],
        n=["a kneeling pose", "a kneel", "a kneeling position", "a kneeling stance"]),
    "lunge": dict(
        v=["lunge", "lunge forward", "do a lunge", "step into a deep lunge",
           "take a big step forward & bend the front knee", "drop into a lunge", "lunge with one leg forward",
           "stretch in a lunge", "step forward into a lunge", "lunge forward on {p} {lead} leg"],
        w=["one leg far forward with the knee bent and the other stretched back", "feet far apart front to back",
           "front knee bent and back leg extended", "legs split front and back", "the {lead} leg bent in front",
           "the {trail} leg stretched out behind"],
        n=["a lunge", "a deep lunge", "a forward lunge", "a lunging stance", "a split stance",
           "a lunge on the {lead} leg"]),
    "stand on side leg": dict(
        v=["stand on {p} {side} leg", "balance on {p} {side} leg", "stand on one leg, the {side} one",
           "lift {p} {other} foot off the ground", "balance on one foot", "raise {p} {other} leg & balance on the {side} one",
           "hop on {p} {side} foot", "hold {p} {other} foot up", "stand on {p} {side} foot",
           "pull up {p} {other} leg", "balance on the {side} leg"],
        w=["{p} {other} foot off the ground", "the {other} leg raised", "all {p} weight on the {side} leg",
           "the {other} foot lifted", "only the {side} foot on the ground", "one foot in the air"],
        n=["a one-legged stance on the {side} leg", "a balance on the {side} foot",
           "a flamingo pose on the {side} leg", "a single-leg balance", "a one-legged stand"]),
    "side front kick": dict(
        v=["kick forward with {p} {side} leg", "do a front kick with the {side} leg", "kick {p} {side} foot up high",
           "throw a {side} front kick", "kick straight ahead with the {side} foot",
           "swing {p} {side} leg up in front", "raise {p} {side} leg high in front", "kick out with {p} {side} leg",
           "snap a kick forward with the {side} foot", "kick high with the {side} leg"],
        w=["the {side} foot kicking high in front", "{p} {side} leg raised high and forward",
           "the {side} leg extended forward at hip height", "{p} {side} foot up in a kick",
           "the {side} leg kicked out in front"],
        n=["a {side} front kick", "a high kick with the {side} leg", "a forward kick of the {side} foot",
           "a {side}-legged front kick", "a karate kick with the {side} leg"]),
    "bend forward": dict(
        v=["bend forward", "bend over", "lean far forward", "bend at the waist", "tip {p} torso forward",
           "fold forward from the hips", "hinge forward at the hips", "bow deeply", "bend {p} upper body forward",
           "stoop over", "bow"],
        w=["torso bent forward", "bent over at the waist", "{p} upper body tilted far forward",
           "back bent forward", "the chest tipped toward the ground"],
        n=["a forward bend", "a deep bow", "a bent-over pose", "a forward fold", "a bow"]),
    "touch toes": dict(
        v=["touch {p} toes", "reach down to {p} toes", "bend down & touch {p} feet",
           "fold forward & reach for {p} toes", "stretch down toward the floor", "reach for the ground",
           "bend over to touch {p} toes", "put {p} hands down by {p} feet", "touch the floor"],
        w=["hands reaching down to the toes", "{p} hands below {p} knees", "the hands near the feet",
           "fingers touching the toes", "hands down near the floor"],
        n=["a toe touch", "a forward fold to the toes", "a hamstring stretch", "a toe-touching stretch"]),
    "lean back": dict(
        v=["lean back", "lean backwards", "arch {p} back", "tilt {p} upper body back", "bend backwards",
           "lean {p} torso back", "arch backwards", "lean back slightly", "recline {p} upper body"],
        w=["torso tilted back", "{p} back arched", "upper body leaning backwards", "the chest pushed up and back",
           "shoulders behind the hips"],
        n=["a backward lean", "a back arch", "a backbend", "a lean backwards"]),
    "lean side": dict(
        v=["lean to the {side}", "lean {side}", "tilt {p} torso to the {side}", "bend sideways to the {side}",
           "lean over to {p} {side}", "tip {p} upper body to the {side}", "do a side bend to the {side}",
           "sway to the {side}", "bend to the {side} side"],
        w=["torso tilted to the {side}", "{p} upper body leaning {side}", "the body bent sideways to the {side}",
           "{p} torso tipped to the {side}", "shoulders tilted toward the {side}"],
        n=["a side bend to the {side}", "a {side} lean", "a lean to the {side}", "a sideways stretch to the {side}"]),
    "stride": dict(
        v=["take a step", "step forward", "stride", "walk forward", "stride ahead", "take a long step",
           "step out with one foot", "move one foot ahead of the other", "step forward with {p} {lead} foot",
           "walk with a long stride", "put {p} {lead} foot forward"],
        w=["one foot in front of the other", "{p} legs apart front to back", "one leg forward and one leg back",
           "the {lead} foot in front", "the {trail} foot behind", "feet staggered", "the {lead} leg ahead"],
        n=["a stride", "a walking step", "a mid-stride pose", "a step forward", "a staggered stance",
           "a step with the {lead} foot"]),
    "sit": dict(
        v=["sit", "sit down", "sit on a chair", "take a seat", "sit upright", "be seated",
           "sit on an invisible chair", "sit with {p} thighs level", "sit as if on a stool", "perch on a seat"],
        w=["thighs horizontal and knees bent", "knees bent at a right angle", "{p} thighs parallel to the floor",
           "the legs bent as if on a chair"],
        n=["a seated pose", "a sitting position", "a chair pose", "a seated posture"]),
    "neutral stand": dict(
        v=["stand still", "stand upright", "stand straight", "stand at ease", "stand relaxed",
           "stand up straight with {p} arms at {p} sides", "stand tall", "stand in a neutral pose",
           "stand normally", "stand with {p} feet together", "stand quietly", "stand at attention", "stand"],
        w=["arms hanging at {p} sides", "arms relaxed by {p} sides", "feet together", "hands down by the sides",
           "arms down", "the body upright and relaxed"],
        n=["a neutral standing pose", "a relaxed stance", "an upright standing pose", "an A-pose", "a rest pose",
           "a neutral pose", "a standing position", "a plain standing posture"]),
    "star": dict(
        v=["do a jumping jack", "make a star shape", "spread {p} arms and legs wide", "jump into a star",
           "form an X with {p} body", "stretch out like a star", "do a star jump", "spread {p} limbs wide",
           "hold a star pose", "spread-eagle"],
        w=["arms and legs spread wide", "arms up in a V and legs apart", "limbs stretched out like a star",
           "arms raised diagonally and feet wide apart", "the body in an X shape"],
        n=["a star jump", "a jumping jack", "a star pose", "an X shape", "a spread-eagle pose", "a star shape"]),
    "side punch": dict(
        v=["punch with {p} {side} hand", "throw a {side} punch", "punch forward with the {side} fist",
           "jab with {p} {side} arm", "strike forward with {p} {side} hand", "throw a straight {side}",
           "punch straight ahead with the {side} arm", "extend {p} {side} fist forward",
           "hit forward with {p} {side} hand", "throw a {side}-handed punch"],
        w=["the {side} arm punching straight forward", "{p} {side} fist thrust out in front",
           "the {side} arm fully extended forward", "{p} {side} hand punching ahead", "the {side} fist out and the {other} fist kept back",
           "the {side} fist shooting forward"],
        n=["a {side} punch", "a {side} jab", "a straight punch with the {side} hand", "a {side}-handed punch",
           "a boxing punch with the {side} fist"]),
    # Postures (not among posecodes.CONCEPTS, but salient when present).
    "upside down": dict(
        v=["hang upside down", "turn upside down", "flip over", "go head over heels", "do a handstand",
           "balance upside down"],
        w=["the body upside down", "the head below the hips", "the body inverted", "the feet above the head"],
        n=["an inverted pose", "an upside-down position", "a handstand"]),
    "lying down": dict(
        v=["lie down", "lie on the ground", "lie flat", "stretch out on the floor", "lie on the floor"],
        w=["the body horizontal", "lying on the floor", "stretched out on the ground"],
        n=["a lying pose", "a horizontal position", "a lying-down position"]),
    "on all fours": dict(
        v=["get down on all fours", "crawl on hands and knees", "kneel on hands and knees",
           "rest on {p} hands and knees"],
        w=["hands and knees on the ground", "on all fours", "both hands on the floor"],
        n=["an all-fours position", "a tabletop position", "a crawling position"]),
    "standing": dict(v=["stand", "stand up", "stand upright", "stand on both feet", "stand"],
                     w=["standing"], n=["a standing pose"]),
}
SIDED = {"left arm up": "side arm up", "right arm up": "side arm up", "stand on left leg": "stand on side leg",
          "stand on right leg": "stand on side leg", "left front kick": "side front kick",
          "right front kick": "side front kick", "lean left": "lean side", "lean right": "lean side",
          "left punch": "side punch", "right punch": "side punch"}

# Body-part states: code -> (nouns, adjectives, verbs); "{s}" = the side's word. Codes present on both
# sides merge into one plural fact ("both elbows bent"), as PoseScript's aggregation does.
PARTS = {  # part: (singular nouns, plural nouns)
    "elbow": (["{p} {s} elbow", "the {s} elbow", "{p} {s} arm"], ["both elbows", "{p} elbows", "both arms"]),
    "knee": (["{p} {s} knee", "the {s} knee", "{p} {s} leg"], ["both knees", "{p} knees", "both legs"]),
    "hand": (["{p} {s} hand", "the {s} hand", "{p} {s} arm"], ["both hands", "{p} hands", "both arms"]),
    "foot": (["{p} {s} foot", "the {s} foot", "{p} {s} leg"], ["both feet", "{p} feet"]),
    "kneeonly": (["{p} {s} knee", "the {s} knee"], ["both knees", "{p} knees"]),
}
STATES = {  # code suffix: (part, adjectives, verbs, salience)
    "elbow bent": ("elbow", ["bent", "flexed", "bent sharply", "folded"], ["bend {p} {s} elbow", "flex {p} {s} arm"], 0.8),
    "elbow straight": ("elbow", ["straight", "fully extended", "straightened", "kept straight"],
                       ["straighten {p} {s} arm", "keep {p} {s} arm straight"], 0.2),
    "knee bent": ("knee", ["bent", "flexed", "bent deeply"], ["bend {p} {s} knee"], 0.7),
    "knee straight": ("knee", ["straight", "extended", "locked"], ["keep {p} {s} leg straight"], 0.15),
    "hand above head": ("hand", ["above the head", "raised over the head", "up high", "lifted overhead"],
                        ["raise {p} {s} hand above {p} head"], 1.0),
    "hand at shoulder height": ("hand", ["at shoulder height", "level with the shoulders", "held at shoulder level"],
                                [], 0.5),
    "hand low": ("hand", ["hanging low", "lowered", "down by the hips", "relaxed and low"], ["lower {p} {s} arm"], 0.3),
    "hand below knee": ("hand", ["below the knee", "reaching down past the knee", "near the floor"],
                        ["reach down with {p} {s} hand"], 0.8),
    "hand forward": ("hand", ["reaching forward", "stretched out in front", "held out in front"],
                     ["reach forward with {p} {s} hand", "stretch {p} {s} arm forward"], 0.8),
    "hand out": ("hand", ["out to the side", "extended sideways", "held away from the body"],
                 ["stretch {p} {s} arm out to the side"], 0.8),
    "hand behind": ("hand", ["behind the body", "reaching back", "swung back"],
                    ["put {p} {s} hand behind {p} back", "reach back with {p} {s} arm"], 0.8),
    "hand on head": ("hand", ["on the head", "touching the head", "resting on the head"],
                     ["touch {p} head with {p} {s} hand", "put {p} {s} hand on {p} head"], 1.0),
    "hand past midline": ("hand", ["across the body", "crossing the midline", "reaching across the chest"],
                          ["reach across {p} body with {p} {s} hand"], 0.7),
    "foot lifted": ("foot", ["off the ground", "lifted", "raised off the floor", "in the air"],
                    ["lift {p} {s} foot", "raise {p} {s} foot off the ground"], 1.0),
    "foot forward": ("foot", ["forward", "in front", "placed ahead"], ["put {p} {s} foot forward"], 0.5),
    "knee raised": ("kneeonly", ["raised", "lifted high", "pulled up toward the chest", "up"],
                    ["raise {p} {s} knee", "lift {p} {s} knee high"], 1.0),
    "knee down": ("kneeonly", ["on the ground", "touching the floor", "down on the floor"],
                  ["put {p} {s} knee on the ground"], 1.0),
}
GLOBAL_STATES = {  # code: (nouns, adjectives, verbs, salience)
    "hands together": (["{p} hands", "both hands", "the hands"], ["together", "close together", "touching", "joined"],
                       ["bring {p} hands together", "put {p} hands together", "clasp {p} hands"], 0.9),
    "hands wide apart": (["{p} hands", "the hands"], ["wide apart", "far apart", "spread far from each other"], [], 0.5),
    "knees together": (["{p} knees", "the knees"], ["together", "close together", "pressed together"],
                       ["keep {p} knees together"], 0.4),
    "knees apart": (["{p} knees", "the knees"], ["apart", "spread apart", "wide apart"], ["spread {p} knees"], 0.6),
    "feet together": (["{p} feet", "the feet"], ["together", "close together", "side by side"],
                      ["keep {p} feet together"], 0.25),
    "feet wide apart": (["{p} feet", "the legs", "{p} legs"], ["wide apart", "spread wide", "far apart"],
                        ["spread {p} legs wide", "plant {p} feet wide apart"], 0.8),
    "legs crossed": (["{p} legs", "the ankles"], ["crossed", "crossed over each other"], ["cross {p} legs"], 0.8),
    "upright": (["{p} torso", "{p} back", "the upper body"], ["upright", "straight", "vertical", "erect"],
                ["keep {p} back straight"], 0.1),
    "torso twisted left": (["{p} torso", "{p} upper body", "the shoulders"],
                           ["twisted to the left", "turned to the left", "rotated left"],
                           ["twist {p} torso to the left", "turn {p} shoulders to the left"], 0.8),
    "torso twisted right": (["{p} torso", "{p} upper body", "the shoulders"],
                            ["twisted to the right", "turned to the right", "rotated right"],
                            ["twist {p} torso to the right", "turn {p} shoulders to the right"], 0.8),
    "head turned left": (["{p} head", "the face"], ["turned to the left", "facing left", "turned left"],
                         ["turn {p} head to the left", "look to the left", "glance left",
                          "look over {p} left shoulder"], 1.0),
    "head turned right": (["{p} head", "the face"], ["turned to the right", "facing right", "turned right"],
                          ["turn {p} head to the right", "look to the right", "glance right",
                           "look over {p} right shoulder"], 1.0),
    "looking up": (["{p} head", "the chin", "{p} face"], ["tilted up", "raised", "turned upward"],
                   ["look up", "gaze upward", "look up at the sky", "tilt {p} head back", "raise {p} chin"], 1.0),
    "looking down": (["{p} head", "the chin", "{p} face"], ["tilted down", "lowered", "bowed"],
                     ["look down", "gaze at the floor", "look at {p} feet", "lower {p} head", "bow {p} head"], 1.0),
    "head tilted left": (["{p} head"], ["tilted to the left", "cocked to the left"], ["tilt {p} head to the left"], 0.7),
    "head tilted right": (["{p} head"], ["tilted to the right", "cocked to the right"],
                          ["tilt {p} head to the right"], 0.7),
}
POSTURES = {"upside down": 2.0, "lying down": 2.0, "on all fours": 2.0, "standing": 0.15}

# Mocap clip actions: keyword in the clip name -> (verbs, nouns). Checked in this order.
ACTIONS = [
    (("getup", "get_up", "getting", "standup", "stand_up", "rise"), "getting up", dict(
        v=["get up", "stand up", "rise from the floor", "get up off the ground", "push up to standing",
           "pick {self} up", "climb back to {p} feet"], n=["a rise from the ground", "a get-up"])),
    (("cartwheel",), "cartwheel", dict(
        v=["do a cartwheel", "cartwheel", "turn a cartwheel", "perform a cartwheel",
           "wheel sideways over {p} hands"], n=["a cartwheel", "a sideways cartwheel"])),
    (("backflip", "flip", "somersault"), "backflip", dict(
        v=["do a backflip", "flip backwards", "perform a back somersault", "do a back tuck",
           "somersault backwards"], n=["a backflip", "a back somersault", "a back tuck"])),
    (("crawl",), "crawling", dict(
        v=["crawl", "crawl on all fours", "crawl along the floor", "creep on hands and knees", "crawl forward"],
        n=["a crawl", "a crawling motion"])),
    (("roll",), "rolling", dict(
        v=["roll", "roll on the floor", "tumble", "roll over", "do a forward roll", "roll across the ground"],
        n=["a roll", "a forward roll", "a tumble"])),
    (("spin", "turn", "twirl", "pirouette"), "spinning", dict(
        v=["spin", "spin around", "turn around", "twirl", "pivot", "rotate in place", "do a spin"],
        n=["a spin", "a turn", "a twirl", "a pirouette"])),
    (("kick",), "kicking", dict(
        v=["kick", "throw a kick", "kick out", "do a kick", "kick the air", "deliver a kick"],
        n=["a kick", "a kicking motion", "a martial arts kick"])),
    (("punch", "box", "jab", "strike"), "punching", dict(
        v=["punch", "throw a punch", "box", "jab", "throw punches", "shadowbox", "strike with a fist"],
        n=["a punch", "a boxing move", "a jab", "a punching motion"])),
    (("danc",), "dancing", dict(
        v=["dance", "dance around", "bust a move", "groove to music", "do a dance move", "dance energetically"],
        n=["a dance", "a dance move", "a dance step", "a dance routine"])),
    (("jump", "hop", "leap"), "jumping", dict(
        v=["jump", "leap", "hop", "jump up", "spring into the air", "jump in place", "leap up"],
        n=["a jump", "a leap", "a hop"])),
    (("run", "jog", "sprint"), "running", dict(
        v=["run", "jog", "sprint", "run forward", "jog along", "dash ahead", "run fast"],
        n=["a run", "a jog", "a sprint", "a running stride"])),
    (("walk", "stroll", "march"), "walking", dict(
        v=["walk", "walk forward", "stroll", "take a walk", "walk along", "amble along", "march"],
        n=["a walk", "a walking motion", "a walking step", "a stroll"])),
]


def action_phrases(name: str) -> dict:
    """A mocap clip name ("walk", "getup_facedown", "dance_a") -> ``{"name", "v", "n"}`` phrasings."""
    if not isinstance(name, str) or not name.strip():
        raise OohmgError(f"action must be a non-empty clip name, got {name!r}")
    low = name.lower()
    for keys, label, lex in ACTIONS:
        if any(k in low for k in keys):
            v = list(lex["v"])
            if label == "getting up" and ("facedown" in low or "face_down" in low or "prone" in low):
                v += [x + " from lying face down" for x in v[:3]] + ["push up off {p} stomach"]
            elif label == "getting up" and ("faceup" in low or "face_up" in low or "supine" in low):
                v += [x + " from lying on {p} back" for x in v[:3]] + ["sit up & get up"]
            return {"name": label, "v": v, "n": list(lex["n"])}
    words = " ".join(re.findall(r"[a-z]+", low)) or low
    return {"name": words, "v": [f"do a {words} move", f"perform a {words} motion"], "n": [f"a {words} motion"]}


# Subjects, possessives and picture prefixes the templates draw from.
SUBJECTS = [  # (subject, possessive, pronoun for a second sentence)
    ("a person", "their", "they"), ("someone", "their", "they"), ("the person", "their", "they"),
    ("a man", "his", "he"), ("a woman", "her", "she"), ("the man", "his", "he"), ("the woman", "her", "she"),
    ("the figure", "its", "it"), ("a figure", "its", "it"), ("a human", "their", "they"),
    ("an individual", "their", "they"), ("a guy", "his", "he"), ("a girl", "her", "she"), ("a boy", "his", "he"),
    ("the character", "their", "they"), ("an athlete", "their", "they"), ("a dancer", "their", "they"),
    ("a 3d figure", "its", "it"), ("a mannequin", "its", "it"), ("this person", "their", "they"),
    ("the subject", "their", "they"), ("a kid", "their", "they"), ("an avatar", "its", "it"),
    ("a young man", "his", "he"), ("an old woman", "her", "she"), ("a lady", "her", "she"),
]
REFLEXIVE = {"his": "himself", "her": "herself", "their": "themselves", "its": "itself", "your": "yourself",
              "the": "oneself"}
PREFIXES = ["a photo of", "an image of", "a picture of", "a render of", "a 3d model of", "a drawing of",
             "a snapshot of", "a still of", "a sketch of", "an illustration of"]
_IRREGULAR_3 = {"be": "is", "have": "has", "do": "does", "go": "goes"}
_IRREGULAR_ING = {"be": "being", "lie": "lying", "die": "dying", "tie": "tying"}
_DOUBLE = {"sit", "squat", "get", "put", "run", "step", "drop", "hop", "jog", "stop", "grip", "swim", "spin",
           "clap", "flip", "tip", "nod", "wrap", "skip", "slip", "trip", "hug", "tap", "pat", "bob", "snap",
           "grab", "drag", "wag", "shrug", "strut", "plop"}


def v3(phrase: str, plural: bool = False) -> str:
    """Base-form verb phrase -> third person present ("squat down" -> "squats down"); " & " joins verbs."""
    if " & " in phrase:
        return " and ".join(v3(p, plural) for p in phrase.split(" & "))
    w, _, rest = phrase.partition(" ")
    if plural:
        w = "are" if w == "be" else w
    elif w in _IRREGULAR_3:
        w = _IRREGULAR_3[w]
    elif w.endswith(("s", "sh", "ch", "x", "z", "o")):
        w += "es"
    elif len(w) > 1 and w.endswith("y") and w[-2] not in "aeiou":
        w = w[:-1] + "ies"
    else:
        w += "s"
    return w + (" " + rest if rest else "")


def ving(phrase: str) -> str:
    """Base-form verb phrase -> gerund ("sit down" -> "sitting down"); " & " joins verbs."""
    if " & " in phrase:
        return " and ".join(ving(p) for p in phrase.split(" & "))
    w, _, rest = phrase.partition(" ")
    if w in _IRREGULAR_ING:
        w = _IRREGULAR_ING[w]
    elif w in _DOUBLE:
        w = w + w[-1] + "ing"
    elif w.endswith("e") and not w.endswith(("ee", "ye", "oe")) and len(w) > 2:
        w = w[:-1] + "ing"
    else:
        w += "ing"
    return w + (" " + rest if rest else "")

