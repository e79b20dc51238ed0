"""Learning on Factored-NLPs: the paper's GNN (§IV-C), its MLP baselines (§VI-C), training, Tables I–II.

Everything here reads `gtsam_fnlp.records.GraphRecord`s only, so it works for any domain.

    from gnn.train import train
    result = train(records, arch="gnn", epochs=50, seed=0, out="model.pt")
    from gnn.predict import load_model, scores
    p_feasible = scores(load_model("model.pt"), nlp_or_record)
"""

from gnn.errors import ModelMismatchError

__all__ = ["ModelMismatchError"]
