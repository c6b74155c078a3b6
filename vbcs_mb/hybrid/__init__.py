"""The substructured hybrid test: numerical substructure <-> controller -> site (actuators + specimen).

This folder holds the loop (the experimental setup :mod:`.rig`, :mod:`.control` with its
compensators, :mod:`.gate`, :mod:`.loop`, :mod:`.experiment`, :mod:`.report`) and the
:mod:`.site` interface; :mod:`.lab` is the virtual lab, :mod:`.link` the network link to a
remote one."""
