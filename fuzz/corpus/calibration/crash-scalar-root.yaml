sce:mah [1]
