"""The policies the controller runs, in pure numpy: the common interface (:mod:`.base`), each kind
(:mod:`.networks`, :mod:`.tvlg`, :mod:`.pd_hop`, by name in :mod:`.kinds`) and the policy file format
(:mod:`.file`)."""
