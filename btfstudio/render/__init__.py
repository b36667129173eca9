"""OpenGL rendering (moderngl) without Qt: headless on EGL or on the context of a Qt widget. GLSL lives in btfstudio/shaders."""
