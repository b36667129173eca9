"""Models of a BTF: the kind registry, model description, tiling, pyramid, texture similarity, reflectance/ and mrf/."""
