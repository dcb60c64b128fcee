WALK
Upper-Body WAVE
FLY for 2 s
