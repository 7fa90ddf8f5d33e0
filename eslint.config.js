// ESLint for the operator page's modules (make lint); TypeScript checks their types (jsconfig.json).
import js from "@eslint/js";
import globals from "globals";

export default [
  js.configs.recommended,
  {
    files: ["operator/src/teleview/operator/static/*.js"],
    languageOptions: { ecmaVersion: 2022, sourceType: "module", globals: globals.browser },
    rules: { "no-unused-vars": ["error", { args: "after-used" }], eqeqeq: "error", "prefer-const": "error" },
  },
];
