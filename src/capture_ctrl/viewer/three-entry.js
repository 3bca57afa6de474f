export { AmbientLight, AxesHelper, BoxGeometry, BufferGeometry, Color, CylinderGeometry, DirectionalLight, Float32BufferAttribute,
  Group, Line, LineBasicMaterial, Matrix4, Mesh, MeshStandardMaterial, PerspectiveCamera, Quaternion, Scene, SphereGeometry,
  Vector3, WebGLRenderer, GridHelper } from 'three';
export { OrbitControls } from 'three/addons/controls/OrbitControls.js';
export { STLLoader } from 'three/addons/loaders/STLLoader.js';
export { ColladaLoader } from 'three/addons/loaders/ColladaLoader.js';
export { OBJLoader } from 'three/addons/loaders/OBJLoader.js';
