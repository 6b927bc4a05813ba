// Entry of the web player's three.js bundle (esbuild -> one IIFE, inlined into each exported .html).
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";

globalThis.THREE = THREE;
globalThis.GLTFLoader = GLTFLoader;
globalThis.OrbitControls = OrbitControls;
