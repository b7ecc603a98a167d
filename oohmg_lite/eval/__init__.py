"""What measures the method: the paper's metrics (``metrics``), its baselines (``baselines``), retrieval
and concept checks (``retrieval``), the experiments of the notebooks (``experiments``), the held-out
paraphrase suite (``heldout``), the named pose methods (``methods``) and the speed benchmark (``bench``).

The method's modules (``oohmg_lite.tpa``, ``oohmg_lite.text2pose``, ...) never import from here.
"""
