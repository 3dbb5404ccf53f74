import { defineConfig } from "vite";

// The console is served by the API server at /console/ (frontend/dist); pip.html is the referee's
// picture-in-picture of a node's camera (docs/referee.md), built beside it.
export default defineConfig({
  base: "/console/",
  build: {
    outDir: "dist",
    emptyOutDir: true,
    target: "es2022",
    rollupOptions: { input: { console: "index.html", pip: "pip.html" } },
  },
  server: { proxy: { "/api": "http://127.0.0.1:8000" } },
});
