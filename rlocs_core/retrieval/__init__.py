"""Global retrieval: mapping pairs and query retrieval, the faiss search, the revisited
Oxford/Paris protocol, training.
"""
