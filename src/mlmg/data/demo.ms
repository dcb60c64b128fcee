# The demo script: the thesis' showcase on the bundled Bandai clips.
# One command per line; a line with "for" holds that long once every part has arrived.
WALK for 4 sec
WALK with Upper-Body TALK for 5 sec
WALK with Upper-Body WAVE for 4 sec
IDLE for 3 sec
TALK and IDLE for 4 sec
WALK with Upper-Body TALK with Left-Arm WAVE for 5 sec
WALK for 3 sec
