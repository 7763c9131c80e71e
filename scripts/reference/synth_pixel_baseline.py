# Per-pixel RGB baseline on a synthesised world: a 5-bit-per-channel colour histogram
# classifier (Bayes-optimal per pixel, no context) fitted on the train run, mIoU on the
# eval run. Usage: .venv/bin/python scripts/reference/synth_pixel_baseline.py OUT_DIR
import numpy as np, glob, cv2, sys
root=sys.argv[1]
def load(run, step):
    X=[];Y=[]
    files=sorted(glob.glob(f"{root}/{run}/camera/images/*.png"))[::step]
    for f in files:
        i=f.split('/')[-1]
        im=cv2.imread(f)[:,:,::-1]
        lb=cv2.imread(f"{root}/{run}/gt/labels/{i}",cv2.IMREAD_UNCHANGED)
        X.append(im.reshape(-1,3));Y.append(lb.reshape(-1))
    return np.concatenate(X),np.concatenate(Y)
Xt,Yt=load("train",5); Xe,Ye=load("eval",2)
def q(X): X=(X>>3).astype(np.int64); return X[:,0]*1024+X[:,1]*32+X[:,2]
qt=q(Xt); m=Yt<4
H=np.zeros((32768,4))
np.add.at(H,(qt[m],Yt[m]),1)
# class-prior-free argmax of joint counts (Bayes optimal for pixel accuracy)
pred=H.argmax(1)[q(Xe)]
ious=[]
for c in range(4):
    v=Ye<4
    inter=((pred==c)&(Ye==c)&v).sum(); uni=(((pred==c)|(Ye==c))&v).sum()
    ious.append(inter/max(uni,1))
print("per-pixel RGB histogram classifier IoU (obst, road, ped, cross):",np.round(np.array(ious)*100,1),"mIoU",round(np.mean(ious)*100,1))
print("class shares eval:",[round(((Ye==c).sum()/len(Ye))*100,1) for c in [0,1,2,3,255]])
